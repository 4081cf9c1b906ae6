"""Hardware in the loop: the frames of the board protocol (protocol), the host's request loop (link), the
emulated boards (boards), and the run that puts a board in the closed loop (runner)."""
