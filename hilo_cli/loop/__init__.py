"""Running a problem: its assembly from a spec file (problem), the closed loop of controller and plant
(closed_loop), and what the loop scored (metrics)."""
