# heavy state weights and a cheap force: fast, but up to 91 N
controller:
  Q: [100, 100, 1, 1]
  R: 0.01
