"""Saving reward networks as data: a JSON config plus a weights file, written atomically."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Collection, Iterator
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
    handle, name = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as file:
            file.write(data.encode() if isinstance(data, str) else data)
        os.chmod(name, 0o666 & ~_umask())  # mkstemp makes it private; the file gets a new file's permissions
        os.replace(name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(name)
        raise
    return path


def unreadable_reason(path: str | os.PathLike, error: BaseException) -> str:
    """
    Why the file ``path`` could not be read, as one line for a message: ``"empty file"`` where it has no bytes,
    else the error's text (on one line), or its type where it has none (``EOFError``, say).

    :param path: the file
    :param error: what reading it raised
    """
    with contextlib.suppress(OSError):
        if Path(path).stat().st_size == 0:
            return "empty file"
    return " ".join(str(error).split()) or type(error).__name__


def read_json_object(path: str | os.PathLike, what: str) -> dict[str, Any]:
    """
    The JSON object in the file ``path``, or a ``ValueError`` naming the file: not JSON, or JSON but no object.

    :param path: the file
    :param what: what the file should hold, for the message (``"a ranker's metrics"``)
    """
    try:
        data = json.loads(Path(path).read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{path} is not valid JSON: {unreadable_reason(path, error)}") from error
    if not isinstance(data, dict):
        raise ValueError(f"{path} is not {what}: it holds {json.dumps(data)[:40]}, not a JSON object")
    return data


def _umask() -> int:
    """This process's umask, read without changing it (``os.umask`` would, for a moment, for every thread)."""
    with contextlib.suppress(OSError, ValueError), open("/proc/self/status") as status:
        for line in status:
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    return 0o022


def _new_folder(parent: Path, prefix: str) -> Path:
    """A new, uniquely named folder in ``parent``, with a new folder's permissions (``mkdtemp``'s are private)."""
    while True:
        folder = parent / f"{prefix}{secrets.token_hex(6)}"
        try:
            folder.mkdir()
            return folder
        except FileExistsError:
            continue


def _check_parents(path: Path, what: str) -> None:
    """Refuse a ``path`` that is, or lies under, a file, or beside which no new folder can be made."""
    check_writable_folder(path, what, beside=True)


def check_writable_folder(path: str | os.PathLike, what: str, beside: bool = False) -> None:
    """
    Refuse, before any work, a folder ``path`` that cannot be made or written: it is, or lies under, a file, or
    the nearest existing folder it would be made in refuses a new file (tried with a temporary file, removed at
    once). Nothing is created.

    :param path: the folder a command writes (an ``--out``)
    :param what: what is written there, for the message (``"ranker"``)
    :param beside: the folder is written beside ``path`` and moved there (see :func:`write_directory_atomically`):
        its parent must take new files, not ``path`` itself
    :raises FileExistsError: ``path`` or a parent is a file
    :raises OSError: of the error's own type (``PermissionError``, ...): the folder cannot be written
    """
    path = Path(path)
    existing = [folder for folder in (path, *path.parents) if folder.exists()]
    if existing and not existing[0].is_dir():
        raise FileExistsError(f"{existing[0]} is a file, not a folder: a {what} cannot be written to {path}")
    folder = next((f for f in (path.parent if beside else path, *path.parents) if f.is_dir()), Path.cwd())
    try:
        handle, name = tempfile.mkstemp(prefix=".write-check-", dir=folder)
    except OSError as error:
        raise type(error)(f"{folder}: {error.strerror or error}: a {what} cannot be written to {path}") from error
    os.close(handle)
    os.unlink(name)


def check_replaceable(path: str | os.PathLike, names: Collection[str], what: str) -> None:
    """
    Refuse to replace ``path`` with a new ``what`` if anything but ``names`` would be lost: ``path`` must be
    absent, or a folder whose files all have names in ``names`` (paths relative to ``path``, such as
    ``"eval/summary.json"``): an earlier ``what``, or nothing.

    >>> import tempfile; folder = Path(tempfile.mkdtemp())
    >>> check_replaceable(folder / "eval", {"summary.json"}, "ranker evaluation")   # absent: fine
    >>> _ = (folder / "notes.txt").write_text("mine")
    >>> check_replaceable(folder, {"summary.json"}, "ranker evaluation")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    FileExistsError: ... holds notes.txt, which writing a ranker evaluation there would delete: ...

    :param path: where the new folder goes
    :param names: the files an earlier ``what`` there may hold, relative to ``path``; a name ending in ``/``
        (``"eval/videos/"``) is a folder whose files may all be replaced
    :param what: what is written there, for the message (``"ranker evaluation"``)
    """
    path = Path(path)
    _check_parents(path, what)
    if not path.exists():
        return
    folders = tuple(name for name in names if name.endswith("/"))
    foreign = sorted({file.relative_to(path).parts[0] + ("/" if file.parent != path else "")
                      for file in path.rglob("*")
                      if not file.is_dir() and file.relative_to(path).as_posix() not in names
                      and not file.relative_to(path).as_posix().startswith(folders)})
    if foreign:
        listed = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise FileExistsError(f"{path} holds {listed}, which writing a {what} there would delete: choose another "
                              "folder, or remove it")


def check_model_dir_replaceable(path: str | os.PathLike, kind: str, names: Collection[str]) -> None:
    """
    Refuse to save a ``kind`` at ``path`` unless it is absent, empty, or an earlier saved ``kind`` (its
    ``config.json`` says so) holding files named in ``names`` only (see :func:`check_replaceable`).

    :param path: the model directory to write
    :param kind: ``"ranker"`` or ``"discriminator"``
    :param names: the files an earlier save there may hold (besides ``config.json`` and ``weights.pt``)
    """
    path = Path(path)
    config = path / CONFIG_FILE
    if config.is_file():
        try:
            saved_kind = json.loads(config.read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            saved_kind = None
        if saved_kind != kind:
            raise FileExistsError(f"{path} holds no saved {kind} ({config} says {saved_kind!r}): saving a {kind} "
                                  "there would delete it; choose another folder, or remove it")
    check_replaceable(path, {CONFIG_FILE, WEIGHTS_FILE, *names}, kind)


def write_directory_atomically(path: str | os.PathLike, fill: Callable[[Path], None],
                               check: Callable[[Path], None] | None = None) -> Path:
    """
    Create the directory ``path`` so that it either appears complete or not at all.

    ``fill`` writes into a temporary sibling directory, which then takes ``path``'s place; an existing
    directory at ``path`` is only removed once the new one is in place.

    :param path: the directory to create or replace
    :param fill: writes the directory's contents into the folder it is given
    :param check: for a path a user chose, raises ``FileExistsError`` if what is at ``path`` must not be replaced
        (e.g. :func:`check_replaceable`). It is called before ``fill``, and again after it: if something that
        must not be replaced appeared meanwhile, the new directory is kept beside ``path`` under another name,
        which the error gives. ``None`` for folders the caller owns (a run's checkpoint), replaced whatever
        they hold
    :return: the final path
    """
    path = Path(path)
    if check is not None:
        check(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_folder(path.parent, f".{path.name}.tmp-")
    try:
        fill(tmp)
        if check is not None:
            try:
                check(path)
            except FileExistsError as error:
                kept = _new_folder(path.parent, f"{path.name}.unsaved-")
                os.replace(tmp, kept)  # what was just made is not thrown away
                raise FileExistsError(f"{error}; the new one is kept in {kept}") from error
        if path.exists():
            old = _new_folder(path.parent, f".{path.name}.old-")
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
    replaces: Collection[str] = (),
) -> Path:
    """
    Save a network as ``config.json`` + ``weights.pt`` (a plain state dict of tensors).

    :param path: target directory; an existing one is replaced only if it is an earlier save of this kind whose
        files are all among those this save writes or ``replaces`` names (see :func:`check_model_dir_replaceable`)
    :param kind: what the network is (``"ranker"``, ``"discriminator"``), checked on load
    :param config: JSON-serialisable description from which the network can be rebuilt
    :param state_dict: the network's tensors
    :param extra_files: more files to write in the same atomic step, ``{file name: bytes or JSON-serialisable data}``
    :param replaces: files an earlier save at ``path`` may hold beyond this one's, e.g. a command's outputs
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

    names = {*(extra_files or {}), *replaces}
    return write_directory_atomically(path, fill, check=lambda folder: check_model_dir_replaceable(folder, kind, names))


def model_dir_sha256(path: str | os.PathLike) -> str:
    """
    The SHA-256 of what :func:`save_model_dir` wrote (its config, then its weights file): two saved networks
    share it only if both files are the same bytes.

    :param path: the directory
    :return: the digest, 64 hex digits
    :raises FileNotFoundError: the directory lacks one of the files
    """
    digest = hashlib.sha256()
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        file = Path(path) / name
        if not file.is_file():
            raise FileNotFoundError(f"{file} is missing: {path} is not a saved network")
        digest.update(f"{name} {file.stat().st_size}\n".encode())  # where one file ends and the next begins
        with file.open("rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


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
        if file.is_symlink():  # never followed: a saved model is its own files, not a pointer to others
            raise ValueError(f"{file} is a symbolic link: a saved {kind}'s files must be regular files (copy the "
                             "file it points to in its place)")
        if not file.is_file():
            raise FileNotFoundError(f"{file} is missing: {path} is not a saved {kind}")
    meta = read_json_object(config_path, f"a saved {kind}'s config")
    if not isinstance(meta.get("config"), dict):  # an object, but not one save_model_dir wrote
        raise ValueError(f"{config_path} is not a saved {kind}'s config (an object with 'kind' and 'config')")
    if meta.get("kind") != kind:
        raise ValueError(f"{path} holds a {meta.get('kind')!r}, not a {kind!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{config_path} has format version {meta.get('format_version')}, expected {FORMAT_VERSION}")
    try:
        state_dict = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises several types for corrupt or unsafe files
        raise ValueError(f"{weights_path} cannot be read as a weights file: {unreadable_reason(weights_path, error)}"
                         ) from error
    return meta["config"], state_dict


@contextlib.contextmanager
def reading_checkpoint_file(path: str | os.PathLike) -> Iterator[None]:
    """
    Turn whatever a damaged file of a checkpoint makes its reader raise (EOFError, a zip, pickle or torch error,
    invalid JSON, a missing key) into one ``ValueError`` that names the file and the reason.

    :param path: the file read inside the ``with`` block
    """
    try:
        yield
    except Exception as error:  # readers of truncated or foreign files raise many types
        raise ValueError(f"{path} cannot be read ({unreadable_reason(path, error)}): the checkpoint is damaged; "
                         "start the run anew in another --out, or restore the file") from error

