#!/usr/bin/env bash
# The library as a TorchRL user installs it: build the wheel, install it with no extras into a
# fresh virtual environment beside torch, and run tests against the installed package, twice:
#   newest  pip resolves pyproject.toml's core ranges from the registry, as for a user; the
#           tests of the transforms, the delay processes, the replay writer and the losses,
#           which need none of the extras (no Hydra, no recipes, no benchmark);
#   floors  every core dependency at the lower bound that pyproject.toml declares; the tests
#           that reach into TorchRL, TensorDict, gymnasium and MuJoCo the most.
# Both run tests/test_install.py (the metadata, and the installed versions within the ranges)
# and print what they installed. torch is the CPU build that scripts/setup.sh pins, installed
# first (an open torch range with no torch installed can pull a multi-GB CUDA build). The
# tests run from a copy of the tree without the package's source, so that `import
# torchrl_delay` finds the installed wheel and nothing else. Exits non-zero when the build, an
# install or a test fails (pytest's exit 5, no tests collected, included).
#
#   bash scripts/ci_wheel.sh              # both passes, in a fresh folder (/dev/shm or /tmp)
#   bash scripts/ci_wheel.sh newest       # one pass
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
PASSES=("$@")
[ "${#PASSES[@]}" -gt 0 ] || PASSES=(newest floors)
for pass in "${PASSES[@]}"; do
  case "$pass" in newest|floors) ;; *) echo "ci_wheel: unknown pass $pass (newest, floors)"; exit 2 ;; esac
done
# The environments (about 1 GiB each, torch's files mostly) go to memory where there is room:
# written to and removed from a busy disk, they can take minutes more.
BASE="${TMPDIR:-/tmp}"
if [ -z "${TMPDIR:-}" ] && [ -w /dev/shm ] && ! findmnt -no OPTIONS /dev/shm 2>/dev/null | grep -q noexec \
   && [ "$(df -Pk /dev/shm | awk 'NR == 2 {print $4}')" -gt $((4 * 1024 * 1024)) ]; then
  BASE=/dev/shm
fi
WORK="$(mktemp -d "$BASE/torchrl_delay-wheel.XXXXXX")"
finish() {  # a failed run's folder is kept to look into, except under CI
  local status=$?
  if [ "$status" -ne 0 ] && [ -z "${CI:-}" ]; then
    echo "ci_wheel: failed (exit $status); its folder is kept: $WORK"
  else
    rm -rf "$WORK"
  fi
}
trap finish EXIT
TORCH="$(grep -o 'torch==[0-9][0-9a-z.+]*' scripts/setup.sh | head -n 1)"
NEWEST_TESTS=(tests/test_install.py tests/test_action_delay.py tests/test_causal_replay.py
              tests/test_delays.py tests/test_freeze.py tests/test_model_based.py
              tests/test_properties.py tests/test_proposition_3_1.py tests/test_timeline.py
              tests/test_bpql_loss.py tests/test_seed_stack.py tests/test_torchrl_private.py
              tests/test_env_integration.py)
FLOORS_TESTS=(tests/test_install.py tests/test_env_integration.py tests/test_action_delay.py
              tests/test_torchrl_private.py tests/test_causal_replay.py tests/test_bpql_loss.py
              tests/test_seed_stack.py tests/test_model_based.py)
# pytest and hypothesis at the lock's versions: the same test tools as the main suite
TOOLS=$(grep -oE '^(pytest|hypothesis)==[^ ]+' requirements.lock | tr '\n' ' ')

# The tree as git would commit it (tracked and untracked files that are not ignored), so that
# no build/ left over from an earlier build leaks into the wheel.
SRC="$WORK/src"
mkdir -p "$SRC"
git ls-files -z --cached --others --exclude-standard \
  | tar --null --ignore-failed-read -T - -cf - 2>/dev/null | tar -xf - -C "$SRC"
SECONDS=0
(cd "$SRC" && "$PYTHON" -m pip wheel --quiet --no-deps . -w "$WORK/dist")
WHEEL=$(ls "$WORK"/dist/torchrl_delay-*.whl)
echo "ci_wheel: built $(basename "$WHEEL") in ${SECONDS}s"
rm -rf "$SRC/torchrl_delay" "$SRC/build"  # the tests import the installed package only

# each core dependency at its lower bound (torch excepted: the pinned CPU build above)
"$PYTHON" - "$SRC/pyproject.toml" > "$WORK/floors.txt" <<'EOF'
import re, sys, tomllib
for text in tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]:
    name = re.match(r"[A-Za-z0-9._-]+", text).group(0)
    lower = re.search(r">=\s*([^,;\s]+)", text)
    if name != "torch" and lower:
        print(f"{name}=={lower.group(1)}")
EOF

for pass in "${PASSES[@]}"; do
  SECONDS=0
  VENV="$WORK/venv-$pass"
  "$PYTHON" -m venv "$VENV"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet "$TORCH"
  case "$pass" in
    newest) constraints=(); tests=("${NEWEST_TESTS[@]}") ;;
    floors) constraints=(-c "$WORK/floors.txt"); tests=("${FLOORS_TESTS[@]}")
            echo "ci_wheel: floors: $(tr '\n' ' ' < "$WORK/floors.txt")" ;;
  esac
  # shellcheck disable=SC2086  # TOOLS is a list of requirements
  "$VENV/bin/python" -m pip install --quiet ${constraints[@]+"${constraints[@]}"} "$WHEEL" $TOOLS
  echo "ci_wheel: $pass: installed in ${SECONDS}s:"
  "$VENV/bin/python" -m pip list --format=freeze 2>/dev/null | sed 's/^/  /'
  where=$(cd "$SRC" && "$VENV/bin/python" -c "import torchrl_delay; print(torchrl_delay.__file__)")
  case "$where" in
    "$VENV"/*) ;;
    *) echo "ci_wheel: torchrl_delay was imported from $where, not the wheel"; exit 1 ;;
  esac
  SECONDS=0
  (cd "$SRC" && "$VENV/bin/python" -m pytest -q -p no:cacheprovider "${tests[@]}")
  echo "ci_wheel: $pass: tests passed in ${SECONDS}s"
done
