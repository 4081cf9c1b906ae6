# IPOPT would load this file as a linear solver library: hilo refuses it
controller:
  solver:
    options: {hsllib: /tmp/libhsl.so}
