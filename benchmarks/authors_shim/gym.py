"""The import name ``gym`` for gymnasium: the authors' BPQL code imports ``gym`` and calls
``gym.make`` and ``gym.Wrapper``; on ``PYTHONPATH`` (``benchmarks/authors_code.py run``) it
runs on gymnasium unmodified."""

from gymnasium import *  # noqa: F403
from gymnasium import Wrapper, make  # noqa: F401
