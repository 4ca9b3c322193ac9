name: constant${.value}
kind: constant
value: 5
