hilo: 1
name: bad
# a comment  with a form feed
model:
  dt: 0.1
