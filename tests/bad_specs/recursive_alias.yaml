hilo: 1
name: bad
model: &m
  dt: 0.1
  inner: *m
