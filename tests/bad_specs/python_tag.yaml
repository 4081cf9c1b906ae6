hilo: 1
name: bad
model: !!python/object/apply:os.system ["echo owned"]
