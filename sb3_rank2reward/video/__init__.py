"""
Video input: finding, sizing up and decoding trajectories (loose files, frame folders, LeRobot datasets),
preprocessing frames, frozen encoders, recording and writing videos.

Layer: video I/O. Imports only the primitives (``spaces``, ``networks``, ``serialization``) and knows nothing
of rewards; imported by the reward models and every layer above them.
"""

from sb3_rank2reward.video.encoders import EncoderConfig, FeatureCache, FrozenEncoder
from sb3_rank2reward.video.lerobot import DatasetSelection
from sb3_rank2reward.video.memory import MemoryBudgetError
from sb3_rank2reward.video.preprocess import FramePreprocessing
from sb3_rank2reward.video.reader import read_trajectories, read_trajectory
from sb3_rank2reward.video.recording import Recording
from sb3_rank2reward.video.sources import TrajectorySource, VideoError, discover, natural_key
from sb3_rank2reward.video.writer import write_video

__all__ = [
    "DatasetSelection",
    "EncoderConfig",
    "FeatureCache",
    "FramePreprocessing",
    "FrozenEncoder",
    "MemoryBudgetError",
    "Recording",
    "TrajectorySource",
    "VideoError",
    "discover",
    "natural_key",
    "read_trajectories",
    "read_trajectory",
    "write_video",
]
