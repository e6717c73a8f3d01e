"""Saving reward networks as data: a JSON config plus a weights file, written atomically."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.pt"
FORMAT_VERSION = 1


def write_directory_atomically(path: str | os.PathLike, fill: Callable[[Path], None]) -> Path:
    """
    Create the directory ``path`` so that it either appears complete or not at all.

    ``fill`` writes into a temporary sibling directory, which then takes ``path``'s place; an existing
    directory at ``path`` is only removed once the new one is in place.

    :param path: the directory to create or replace
    :param fill: writes the directory's contents into the folder it is given
    :return: the final path
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        fill(tmp)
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

    :param path: target directory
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

    return write_directory_atomically(path, fill)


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
    if meta.get("kind") != kind:
        raise ValueError(f"{path} holds a {meta.get('kind')!r}, not a {kind!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{config_path} has format version {meta.get('format_version')}, expected {FORMAT_VERSION}")
    try:
        state_dict = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for corrupt or unsafe files
        raise ValueError(f"{weights_path} cannot be read as a weights file: {error}") from error
    return meta["config"], state_dict
