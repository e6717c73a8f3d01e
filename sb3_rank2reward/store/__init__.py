"""The frame store: a video corpus decoded once into on-disk shards, and pair sampling from it."""

from sb3_rank2reward.store.format import FrameStore, LazyTrajectories, StoreError, TrajectoryEntry
from sb3_rank2reward.store.indexing import IndexReport, check_preprocessing, index_videos

__all__ = [
    "FrameStore",
    "IndexReport",
    "LazyTrajectories",
    "StoreError",
    "TrajectoryEntry",
    "check_preprocessing",
    "index_videos",
]
