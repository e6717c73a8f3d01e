"""One ``sb3-r2r fit-ranker`` run as a library call: read the input (arrays, videos or a frame store), split it
by trajectory, fit, and write the ranker directory with its metrics and held-out curves."""

from __future__ import annotations

import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sb3_rank2reward.analysis.reward_curves import plot_reward_curves, reward_curves
from sb3_rank2reward.data import as_trajectories, is_array_input, load_named_trajectory_arrays, split_trajectories
from sb3_rank2reward.distributed import DistInfo, init_distributed, launched_by_torchrun, shutdown
from sb3_rank2reward.fit_config import FitConfig
from sb3_rank2reward.ranker import Ranker, fit_ranker, view_groups
from sb3_rank2reward.serialization import check_model_dir_replaceable, check_writable_folder
from sb3_rank2reward.store.features import encode_store, features_path, load_store_encoder
from sb3_rank2reward.store.fit import fit_ranker_from_store
from sb3_rank2reward.store.format import INDEX_FILE, FrameStore, LazyTrajectories, read_index
from sb3_rank2reward.store.indexing import check_preprocessing
from sb3_rank2reward.video import DatasetSelection, FeatureCache, FramePreprocessing, FrozenEncoder, read_trajectories
from sb3_rank2reward.video.encoders import ENCODER_FILE
from sb3_rank2reward.video.memory import with_default_size
from sb3_rank2reward.video.recording import HORIZON_FOLDER, RECORDING_FILE, Recording
from sb3_rank2reward.video.sources import VIDEO_SUFFIXES

EVAL_FILES = ("summary.json", "curves.png", "videos/")
"""What ``eval-ranker`` writes into its folder (by default ``RANKER/eval``); ``videos/`` with ``--video``."""
RANKER_DIR_FILES = ("metrics.json", RECORDING_FILE, "val_curves.png", ENCODER_FILE,
                    *(f"eval/{name}" for name in EVAL_FILES))
"""What ``fit-ranker`` and ``eval-ranker`` write into a ranker directory besides its weights: a refit replaces
them (the evaluation is of the ranker replaced), and nothing else."""
NOT_SUMMARISED = ("history", "train_videos", "val_videos", "input", "input_absolute", "input_trajectories", "videos")


@dataclass
class FitRun:
    """
    What :func:`fit_ranker_run` did.

    :param ranker: the fitted ranker (on every rank of a data-parallel fit)
    :param metrics: its training and validation metrics, as saved in ``metrics.json`` (empty on ranks but 0)
    :param wrote: the ranker directory written, or ``None`` on the ranks that do not write it
    """

    ranker: Ranker
    metrics: dict[str, Any]
    wrote: Path | None

    @property
    def summary(self) -> dict[str, Any]:
        """The metrics without the per-step history and the lists of files."""
        return {k: v for k, v in self.metrics.items() if k not in NOT_SUMMARISED}


def is_store(path: Path) -> bool:
    """Whether ``path`` is a store folder (frames or features)."""
    return path.is_dir() and (path / INDEX_FILE).is_file()


def fit_checkpoint(out: Path, resume: bool, check: bool = True) -> Path:
    """
    Where a fit writing ``out`` keeps its training state; one left by an interrupted fit is continued with
    ``resume`` and otherwise refused, never deleted.

    :param out: the ranker directory to write
    :param resume: continue an interrupted fit (``--resume``)
    :param check: refuse an interrupted fit's state without ``resume`` (the process that writes it does)
    """
    checkpoint = out.with_name(f".{out.name}.checkpoint.pt")
    if check and checkpoint.exists() and not resume:
        raise FileExistsError(f"{checkpoint} holds an interrupted fit of {out}: pass --resume to continue it, or "
                              "remove it to start again")
    return checkpoint


def check_out_outside_input(out: Path, path: Path) -> None:
    """
    Refuse a ranker directory ``out`` inside the input folder ``path``: its files would be read as input by the
    next fit from that folder (``weights.pt`` as a video, say).

    :param out: the ranker directory
    :param path: the input folder (or file: nothing is refused)
    """
    if path.is_dir() and path.resolve() in out.resolve().parents:
        raise ValueError(f"--out {out} lies inside the input folder {path}: the ranker's files would then be read "
                         "as input; choose a folder outside it")


def check_not_a_recording_root(path: Path, split: str) -> None:
    """
    Refuse the top folder of a ``record-demos`` recording as input: its ``train/``, ``test/`` and ``horizon/``
    together would mix the held-out episodes into a fit and count ``horizon/``'s copies of each episode twice.

    :param path: the input folder
    :param split: the subfolder the command should read (``"train"`` to fit, ``"test"`` to evaluate)
    """
    if path.is_dir() and Recording.load(path) is not None and (path / split).is_dir():
        raise ValueError(f"{path} is a record-demos recording, whose train/, test/ and {HORIZON_FOLDER}/ hold "
                         f"different or repeated episodes: pass {path / split}")


def read_videos(path: Path, preprocessing: FramePreprocessing, skip_bad: bool,
                encoder: FrozenEncoder | None = None, cache_dir: str | None = None,
                training_batch: int | None = None, memory_limit: float | None = None,
                reports: list[dict] | None = None, frame_shape: tuple[int, ...] | None = None,
                frame_shape_hint: str = "", selection: DatasetSelection | None = None
                ) -> tuple[list[np.ndarray], list[str]]:
    """
    Read a folder of videos (or a LeRobot dataset) for a command, printing warnings (one ``warning:`` line each)
    and skipped files to stderr, and what was done to each video to stdout. ``frame_shape``,
    ``frame_shape_hint`` and ``selection`` are :func:`~sb3_rank2reward.video.read_trajectories`'.

    :param memory_limit: refuse a corpus needing more than this many GiB (default: 80% of what is available)
    :return: the trajectories and their names (source files; for a dataset, file and episode)
    """
    if cache_dir and encoder is not None:
        check_writable_folder(cache_dir, "feature cache (--cache)")  # before any video is encoded
    cache = FeatureCache(cache_dir) if cache_dir and encoder is not None else None
    limit = None if memory_limit is None else int(memory_limit * 1024**3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        frames, sources, problems = read_trajectories(path, preprocessing, skip_bad=skip_bad, encoder=encoder,
                                                      cache=cache, memory_limit=limit,
                                                      training_batch=training_batch, reports=reports,
                                                      frame_shape=frame_shape, frame_shape_hint=frame_shape_hint,
                                                      selection=selection)
    for warning in caught:  # every one, also repeats (one per bad file)
        sys.stderr.write(warnings.formatwarning(warning.message, warning.category, warning.filename, warning.lineno))
    if problems:
        print(f"skipped {len(problems)} bad file(s) of {len(problems) + len(frames)}", file=sys.stderr)
    for report in reports or []:
        done = [f"turned {report['rotation']} degrees (display matrix)"] if report.get("rotation") else []
        if "trimmed" in report:
            start, end = report["trimmed"]
            done.append(f"trimmed {start} idle frames at the start, {end} at the end")
        if done:
            print(f"{report['name']}: {', '.join(done)}; {report['frames']} frames kept")
    return frames, [s.name for s in sources]


def fit_ranker_run(
    input: str | os.PathLike,
    out: str | os.PathLike,
    config: FitConfig | None = None,
    *,
    preprocessing: FramePreprocessing | None = None,
    encoder: FrozenEncoder | None = None,
    resume: bool = False,
    skip_bad: bool = False,
    cache: str | None = None,
    memory_limit: float | None = None,
    selection: DatasetSelection | None = None,
    device: str = "auto",
    dist_timeout: float = 300.0,
    progress_bar: bool = True,
) -> FitRun:
    """
    Fit a ranker on a folder of videos, arrays or a frame store, and write it to ``out`` with ``metrics.json``,
    its recording (camera settings) and the held-out videos' curves, atomically. What ``sb3-r2r fit-ranker``
    does; a frame store may be fitted data-parallel under ``torchrun`` (every rank calls this).

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> for i in range(4):
        ...     np.save(folder / f"demo_{i}.npy", np.linspace(0, 1, 30, dtype=np.float32)[:, None] * [1.0, 2.0])
        >>> run = fit_ranker_run(folder, folder.parent / f"{folder.name}-ranker", FitConfig(n_steps=50),
        ...                      progress_bar=False)
        >>> sorted(p.name for p in run.wrote.iterdir())
        ['config.json', 'metrics.json', 'weights.pt']

    :param input: a folder of videos or frame folders (nested), a LeRobot dataset, ``.npz`` / ``.npy`` arrays,
        or a frame store
    :param out: the ranker directory to write (outside ``input``)
    :param config: how to fit, and the share held out (:class:`~sb3_rank2reward.fit_config.FitConfig`)
    :param preprocessing: videos: the frame preprocessing, saved with the ranker (default: none, frames over
        128 pixels a side resized to 84); a store: must be the store's, if given
    :param encoder: a frozen pretrained encoder whose features the ranker learns from (videos or a frame store)
    :param resume: continue an interrupted fit from its checkpoint (``.OUT.checkpoint.pt`` beside ``out``)
    :param skip_bad: warn about bad files and go on without them (videos)
    :param cache: a folder caching the encoder's features, so that repeated fits skip encoding (videos)
    :param memory_limit: videos: refuse a corpus whose decoded frames and training need more than this many GiB
        (default: 80% of the memory available)
    :param selection: a LeRobot dataset: the camera and episodes to read (default: its one camera, all episodes)
    :param device: a store's fit: ``auto`` (the GPU of ``LOCAL_RANK`` if there is one), ``cpu`` or ``cuda``
    :param dist_timeout: a data-parallel fit: seconds a rank waits for the others before stopping with an error
    :param progress_bar: show a progress bar
    :return: the ranker, its metrics and the directory written
    """
    config = config or FitConfig()
    path, out = Path(input), Path(out)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if is_store(path):
        return _fit_store(path, out, config, preprocessing, encoder, resume, device, dist_timeout, progress_bar)
    check_out_outside_input(out, path)
    check_not_a_recording_root(path, "train")
    check_model_dir_replaceable(out, "ranker", RANKER_DIR_FILES)  # before the training, not after it
    checkpoint = fit_checkpoint(out, resume)
    if launched_by_torchrun():
        raise ValueError(f"{path}: data-parallel fit-ranker reads a frame store; make one first with "
                         "sb3-r2r index-videos")
    recording = None
    reports: list[dict] = []
    if is_array_input(path):
        preprocessing = encoder = None
        trajectories, names = load_named_trajectory_arrays(path)
        if path.is_dir() and any(f.suffix.lower() in VIDEO_SUFFIXES for f in path.iterdir()):
            print(f"note: {path} holds .npy arrays beside videos: the ranker learns from the arrays (states)")
    else:
        preprocessing = preprocessing or FramePreprocessing()
        if encoder is None:
            preprocessing, note = with_default_size(preprocessing, path, selection)
            if note:
                print(f"note: {note}")
        trajectories, names = read_videos(path, preprocessing, skip_bad, encoder, cache,
                                          training_batch=config.batch_size, memory_limit=memory_limit,
                                          reports=reports, selection=selection)
        recording = Recording.find(path)
    trajectories, _ = as_trajectories(trajectories, names=names)  # all checked, each named by its file
    train_idx, val_idx = split_trajectories(len(trajectories), config.val_fraction, config.seed, names)
    ranker, metrics = fit_ranker(
        [trajectories[i] for i in train_idx], config, val_trajectories=[trajectories[i] for i in val_idx] or None,
        frame_preprocessing=None if preprocessing is None else preprocessing.to_json(), checkpoint_path=checkpoint,
        progress_bar=progress_bar, view_groups=view_groups([names[i] for i in train_idx]))
    ranker.input_encoder = encoder
    # the training input, relative to the ranker directory (so that the two can move together), and as it was
    metrics["input"] = os.path.relpath(path.resolve(), out.resolve())
    metrics["input_absolute"] = str(path.resolve())
    metrics["input_trajectories"] = len(trajectories)
    if selection is not None:  # what of the LeRobot dataset was read (train's --expert default)
        metrics["input_selection"] = selection.to_json()
    metrics["train_videos"] = [names[i] for i in train_idx]
    metrics["val_videos"] = [names[i] for i in val_idx]
    if reports:
        metrics["videos"] = {r["name"]: {k: v for k, v in r.items() if k != "name"} for r in reports}
    files: dict = {"metrics.json": metrics}
    if recording is not None:
        files[RECORDING_FILE] = recording.to_json()
    if val_idx and preprocessing is not None:
        curves = reward_curves(ranker, [trajectories[i] for i in val_idx], [names[i] for i in val_idx])
        files["val_curves.png"] = plot_reward_curves(curves, title="held-out videos")
    ranker.save(out, extra_files=files, replaces=RANKER_DIR_FILES)
    return FitRun(ranker, metrics, out)


def _open_store(root: Path, preprocessing: FramePreprocessing | None, encoder: FrozenEncoder | None,
                info: DistInfo) -> tuple[FrameStore, FrozenEncoder | None]:
    """The store to train on (frames, or the encoder's features, computed first if needed) and its encoder."""
    if preprocessing is not None and preprocessing != FramePreprocessing():
        check_preprocessing(root, read_index(root).get("preprocessing"), preprocessing.to_json())
    if encoder is None:
        store = FrameStore(root)
        return store, load_store_encoder(store)
    features = features_path(root, encoder)
    if not (is_store(features) and read_index(features).get("complete")):
        features = encode_store(FrameStore(root), encoder, info)
    return FrameStore(features), encoder


def _fit_store(root: Path, out: Path, config: FitConfig, preprocessing: FramePreprocessing | None,
               encoder: FrozenEncoder | None, resume: bool, device: str, dist_timeout: float,
               progress_bar: bool) -> FitRun:
    """:func:`fit_ranker_run` on a frame store, data-parallel when started by ``torchrun``."""
    writes = int(os.environ.get("RANK", "0")) == 0  # rank 0 writes the ranker; others may see another disk
    if writes:
        check_model_dir_replaceable(out, "ranker", RANKER_DIR_FILES)  # before the training, not after it
    checkpoint = fit_checkpoint(out, resume, check=writes)
    info = init_distributed(dist_timeout, device=None if device == "auto" else device)
    try:
        store, store_encoder = _open_store(root, preprocessing, encoder, info)
        names = store.sources
        train_idx, val_idx = split_trajectories(len(store.trajectories), config.val_fraction, config.seed, names)
        ranker, metrics = fit_ranker_from_store(store, train_idx, val_idx, config,
                                                frame_preprocessing=store.preprocessing, checkpoint_path=checkpoint,
                                                progress_bar=progress_bar, info=info)
        if not info.is_main:
            return FitRun(ranker, {}, None)
        ranker.input_encoder = store_encoder
        metrics["input"] = str(root.resolve())
        metrics["train_videos"] = [names[i] for i in train_idx]
        metrics["val_videos"] = [names[i] for i in val_idx]
        files: dict = {"metrics.json": metrics}
        recording = Recording.find(root)
        if recording is not None:
            files[RECORDING_FILE] = recording.to_json()
        if val_idx:
            curves = reward_curves(ranker, LazyTrajectories(store, val_idx), [names[i] for i in val_idx])
            files["val_curves.png"] = plot_reward_curves(curves, title="held-out videos")
        ranker.save(out, extra_files=files, replaces=RANKER_DIR_FILES)  # rank 0 only, atomically
        return FitRun(ranker, metrics, out)
    finally:
        shutdown(info)
