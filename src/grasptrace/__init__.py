"""grasptrace: grasp recognition and manipulative motion characterization from human hand
motion sequences, after Kang & Ikeuchi (Assembly Plan from Observation)."""

from grasptrace.errors import GrasptraceError

__version__ = "0.1.0"
__all__ = ["GrasptraceError", "__version__"]
