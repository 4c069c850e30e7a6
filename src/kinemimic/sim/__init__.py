"""MuJoCo physics: the robot on a floor, driven at 50 Hz like its servos; stand and fall tests
(:mod:`.physics`), closed-loop imitation (:mod:`.closed_loop`), the virtual robot behind a serial port
(:mod:`.virtual_robot`), finding calibration offsets (:mod:`.calibrate`) and reports (:mod:`.report`)."""

from kinemimic.sim.physics import Replay, SimReport, Simulation, replay, simulate_motion

__all__ = ["Replay", "SimReport", "Simulation", "replay", "simulate_motion"]
