"""Simulator: scenes, grasp synthesis, human-like motion and sensors, written as recordings.

The simulator is the project's test bed: each scenario writes a complete recording bundle
(recording.md) with ``truth.json``. It uses the hand model and its own geometry only, never the
analysis passes.
"""

from grasptrace.simulate.scenarios import SCENARIOS, SimulationConfig, simulate, simulate_suite
from grasptrace.simulate.scenes import SimulationError

__all__ = ["SCENARIOS", "SimulationConfig", "SimulationError", "simulate", "simulate_suite"]
