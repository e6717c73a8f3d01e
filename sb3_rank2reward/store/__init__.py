"""
The frame store: a video corpus decoded once into on-disk shards, pair sampling from it, and fitting a ranker
from it (alone or data-parallel).

Layer: applications. Imports the video I/O, the ranker and the primitives; imported by ``fitting`` and the CLI.
"""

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
