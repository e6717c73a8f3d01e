"""Saving reward networks as data: a JSON config plus a weights file, written atomically."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import torch

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.pt"
FORMAT_VERSION = 1


def write_file_atomically(path: str | os.PathLike, data: bytes | str) -> Path:
    """
    Write ``data`` to the file ``path`` through a temporary file and a rename: a reader, or a crash, sees the old
    file or the new one, never part of one.

    :param path: the file
    :param data: its contents (``str`` is written as UTF-8)
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _check_parents(path: Path, what: str) -> None:
    """Refuse a ``path`` that is, or lies under, a file."""
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                raise FileExistsError(f"{folder} is a file, not a folder: a {what} cannot be written to {path}")
            return


def check_replaceable(path: str | os.PathLike, names: Collection[str], what: str) -> None:
    """
    Refuse to replace ``path`` with a new ``what`` if anything but ``names`` would be lost: ``path`` must be
    absent, or a folder holding nothing but entries named in ``names`` (an earlier ``what``, or nothing).

    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> check_replaceable(folder / "eval", {"summary.json"}, "ranker evaluation")   # absent: fine
    >>> _ = (folder / "notes.txt").write_text("mine")
    >>> check_replaceable(folder, {"summary.json"}, "ranker evaluation")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    FileExistsError: ... holds notes.txt, which writing a ranker evaluation there would delete: ...

    :param path: where the new folder goes
    :param names: the entries (files and folders) that an earlier ``what`` there holds
    :param what: what is written there, for the message (``"ranker evaluation"``)
    """
    path = Path(path)
    _check_parents(path, what)
    if not path.exists():
        return
    foreign = sorted(entry.name for entry in path.iterdir() if entry.name not in names)
    if foreign:
        listed = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise FileExistsError(f"{path} holds {listed}, which writing a {what} there would delete: choose another "
                              "folder, or remove it")


def check_model_dir_replaceable(path: str | os.PathLike, kind: str) -> None:
    """
    Refuse to replace ``path`` with a saved ``kind`` unless it is absent, empty, or an earlier saved ``kind``
    (its ``config.json`` says so) holding files only: a folder of videos, or a ranker with an ``eval/`` folder
    in it, is not replaced.

    :param path: the model directory to write
    :param kind: ``"ranker"`` or ``"discriminator"``
    """
    path = Path(path)
    _check_parents(path, kind)
    if not path.exists() or not any(path.iterdir()):
        return
    try:
        saved_kind = json.loads((path / CONFIG_FILE).read_text()).get("kind")
    except (OSError, ValueError, AttributeError):
        saved_kind = None
    folders = sorted(entry.name for entry in path.iterdir() if entry.is_dir())
    if saved_kind != kind or folders:
        found = f"the folder {folders[0]}/" if saved_kind == kind else f"no saved {kind}"
        raise FileExistsError(f"{path} holds {found}: saving a {kind} there would delete what it holds; choose "
                              "another folder, or remove it")


def write_directory_atomically(path: str | os.PathLike, fill: Callable[[Path], None],
                               check: Callable[[Path], None] | None = None) -> Path:
    """
    Create the directory ``path`` so that it either appears complete or not at all.

    ``fill`` writes into a temporary sibling directory, which then takes ``path``'s place; an existing
    directory at ``path`` is only removed once the new one is in place.

    :param path: the directory to create or replace
    :param fill: writes the directory's contents into the folder it is given
    :param check: for a path a user chose, raises if what is at ``path`` must not be replaced (e.g.
        :func:`check_replaceable`); called before ``fill`` and again before the replacement. ``None`` for folders
        the caller owns (a run's checkpoint), which are replaced whatever they hold
    :return: the final path
    """
    path = Path(path)
    if check is not None:
        check(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        fill(tmp)
        if check is not None:
            check(path)
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it private; the folder gets a new folder's permissions
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            os.replace(path, old / path.name)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def save_model_dir(
    path: str | os.PathLike,
    kind: str,
    config: dict[str, Any],
    state_dict: dict,
    extra_files: dict[str, Any] | None = None,
) -> Path:
    """
    Save a network as ``config.json`` + ``weights.pt`` (a plain state dict of tensors).

    :param path: target directory; an existing one is replaced only if it is an earlier save (see
        :func:`check_model_dir_replaceable`)
    :param kind: what the network is (``"ranker"``, ``"discriminator"``), checked on load
    :param config: JSON-serialisable description from which the network can be rebuilt
    :param state_dict: the network's tensors
    :param extra_files: more files to write in the same atomic step, ``{file name: bytes or JSON-serialisable data}``
    """

    def fill(folder: Path) -> None:
        meta = {"kind": kind, "format_version": FORMAT_VERSION, "config": config}
        (folder / CONFIG_FILE).write_text(json.dumps(meta, indent=2))
        torch.save({k: v.detach().cpu() for k, v in state_dict.items()}, folder / WEIGHTS_FILE)
        for name, data in (extra_files or {}).items():
            if isinstance(data, bytes):
                (folder / name).write_bytes(data)
            else:
                (folder / name).write_text(json.dumps(data, indent=2))

    return write_directory_atomically(path, fill, check=lambda folder: check_model_dir_replaceable(folder, kind))


def load_model_dir(path: str | os.PathLike, kind: str) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """
    Read what :func:`save_model_dir` wrote, without unpickling arbitrary objects.

    :param path: the directory
    :param kind: the kind of network expected there
    :return: the config and the state dict
    """
    path = Path(path)
    config_path, weights_path = path / CONFIG_FILE, path / WEIGHTS_FILE
    for file in (config_path, weights_path):
        if not file.is_file():
            raise FileNotFoundError(f"{file} is missing: {path} is not a saved {kind}")
    try:
        meta = json.loads(config_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{config_path} is not valid JSON: {error}") from error
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise ValueError(f"{config_path} is not a saved {kind}'s config (an object with 'kind' and 'config')")
    if meta.get("kind") != kind:
        raise ValueError(f"{path} holds a {meta.get('kind')!r}, not a {kind!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{config_path} has format version {meta.get('format_version')}, expected {FORMAT_VERSION}")
    try:
        state_dict = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for corrupt or unsafe files
        raise ValueError(f"{weights_path} cannot be read as a weights file: {error}") from error
    return meta["config"], state_dict
