"""Embedded C: the host toolchain and compile cache (toolchain), the generated linear-MPC solver
(codegen), the whole board project around it (c_project), and its ctypes binding (binding)."""
