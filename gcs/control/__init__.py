"""Control layer: the paper's multirotor model, sliding-mode tracking, a PID baseline, streams.

- :mod:`gcs.control.frames` — ENU/FLU, ZYX Euler, W(Θ), quaternions, the NED/FRD edge.
- :mod:`gcs.control.model` — 6-DOF model with spray-mass depletion, battery, actuator limits.
- :mod:`gcs.control.disturbances` — seeded wind, gusts, turbulence, torque, mass step, J error.
- :mod:`gcs.control.allocation` — desired acceleration → thrust and attitude (no h⁻¹).
- :mod:`gcs.control.smc` — the paper's motion and attitude sliding-mode laws.
- :mod:`gcs.control.pid` — cascaded PX4-like PID baseline.
- :mod:`gcs.control.setpoints` — 50 Hz trajectory and SMC attitude/thrust generators.
- :mod:`gcs.control.closed_loop` — fleet closed-loop simulation and tracking figures.
- :mod:`gcs.control.reference` — reference trajectories for tests and benchmarks.

Pure numpy, vectorised over drones, no I/O.
"""
