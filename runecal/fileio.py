"""Atomic file writing, output sets, and the input/output guard shared by every command.

Nothing runecal writes is ever left half-written: content goes to a temporary file in the
destination folder, which is renamed over the destination only once complete. Temporaries are
named ``.runecal-tmp-<pid>-<name>``; one left behind by a killed process (``kill -9``) is
removed by the next runecal process that writes into that folder (its pid is no longer alive).

A command that writes several files (camera.yaml + camera.json + camera.cameramodel; a
target's .json + .svg + .pdf; a report folder) writes them as one :class:`OutputSet`: every
file to a temporary first, then all renamed; if any writer fails nothing is renamed and the
previous outputs stay as they were.

No command writes a file it also reads: :func:`check_outputs` compares resolved paths (the
sibling files of an output set included) and raises :class:`runecal.errors.OutputFileError`.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Union

__all__ = ["TMP_PREFIX", "atomic_path", "write_text", "write_bytes", "write_json", "read_json",
           "json_text", "OutputSet", "check_outputs", "check_replaceable", "FORCE_HELP", "add_force_argument",
           "input_files", "remove_stale_temporaries", "remove_own_temporaries",
           "ensure_folder"]

#: Prefix of every temporary runecal writes (followed by ``<pid>-<name>``).
TMP_PREFIX = ".runecal-tmp-"
_TMP_RE = re.compile(r"^\.runecal-tmp-(\d+)-")
_cleaned: set[str] = set()
#: Temporaries of this process (removed on SIGTERM by :func:`remove_own_temporaries`).
_live: set[str] = set()


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Remove ``.runecal-tmp-<pid>-*`` entries of ``folder`` whose process is gone.

    Returns the paths removed. Entries of live processes (this one included) are kept.
    """
    folder = Path(folder)
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        m = _TMP_RE.match(e.name)
        if not m or _pid_alive(int(m.group(1))):
            continue
        p = Path(e.path)
        try:
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


def remove_own_temporaries() -> None:
    """Remove every temporary this process has created and not yet renamed (signal handlers)."""
    for t in list(_live):
        p = Path(t)
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            elif p.exists() or p.is_symlink():
                p.unlink()
        except OSError:
            pass
        _live.discard(t)


def ensure_folder(folder: str | os.PathLike) -> Path:
    """Create ``folder`` (and parents) if needed, with a clear error when a part is a file.

    Raises
    ------
    OutputFileError
        When ``folder`` or one of its parents exists and is not a folder, or cannot be created.
    """
    from .errors import OutputFileError

    folder = Path(folder)
    for p in [folder, *folder.parents]:
        if p.exists() and not p.is_dir():
            raise OutputFileError(f"cannot write into {folder}: {p} exists and is not a folder")
        if p.exists():
            break
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputFileError(f"cannot create folder {folder}: {e.strerror or e}") from None
    key = str(folder.resolve())
    if key not in _cleaned:
        _cleaned.add(key)
        remove_stale_temporaries(folder)
    return folder


def _tmp_name(path: Path, tag: str = "") -> Path:
    return path.parent / f"{TMP_PREFIX}{os.getpid()}-{tag}{path.name}"


def _chmod_default(p: Path) -> None:
    # give the file the mode a plain open() would (0666 less umask)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(p, 0o666 & ~umask)
    except OSError:
        pass


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    Parameters
    ----------
    path : path-like
        The final destination. Its parent folder is created if needed.
    suffix : str, optional
        Suffix of the temporary file (default: the destination's suffix, so that writers which
        choose their format by extension, e.g. ``cv2.FileStorage``, behave the same).
    """
    path = Path(path)
    ensure_folder(path.parent)
    tmp_path = _tmp_name(path)
    if suffix is not None and not tmp_path.name.endswith(suffix):
        tmp_path = tmp_path.with_name(tmp_path.name + suffix)
    _live.add(str(tmp_path))
    try:
        yield tmp_path
        _chmod_default(tmp_path)
        os.replace(tmp_path, path)
    finally:
        _live.discard(str(tmp_path))
        if tmp_path.exists():
            tmp_path.unlink()


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def json_text(obj: Any, indent: int | None = 1) -> str:
    """The JSON text :func:`write_json` writes."""
    return json.dumps(obj, indent=indent, default=_json_default) + "\n"


def write_json(path: str | os.PathLike, obj: Any, indent: int | None = 1) -> None:
    """Write ``obj`` as JSON atomically (numpy arrays and scalars become lists and numbers)."""
    write_text(path, json_text(obj, indent))


def read_json(path: str | os.PathLike, what: str = "file") -> Any:
    """Read JSON, raising :class:`runecal.errors.InputFileError` with a clear message."""
    from .errors import InputFileError

    try:
        with open(path, "r", encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise InputFileError(f"{what} not found: {path}") from None
    except IsADirectoryError:
        raise InputFileError(f"{what} {path} is a folder, not a file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputFileError(f"cannot read {what} {path}: {e}") from None
    except json.JSONDecodeError as e:
        raise InputFileError(f"{what} {path} is not valid JSON: {e}") from None
    except RecursionError:
        raise InputFileError(f"{what} {path} is nested too deeply to be a runecal file") from None


# ------------------------------------------------------------------------------------------
# Inputs are never outputs
# ------------------------------------------------------------------------------------------

def _key(p: str | os.PathLike) -> str:
    try:
        return str(Path(p).expanduser().resolve())
    except (OSError, RuntimeError):
        return os.path.abspath(str(p))


def check_outputs(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike],
                  command: str = "") -> None:
    """Refuse to write a file the command also reads.

    Parameters
    ----------
    outputs : iterable of path-like
        Every file the command will write (siblings of an output set included, e.g.
        camera.yaml's camera.json and camera.cameramodel). A folder output stands for every
        file under it.
    inputs : iterable of path-like
        Every file (or folder) the command reads.

    Raises
    ------
    OutputFileError
        Naming the output and the input it would replace; or when a parent of an output
        exists and is a file.
    """
    from .errors import OutputFileError

    ins = {}
    for p in inputs:
        if p is None:
            continue
        ins.setdefault(_key(p), str(p))
    for o in outputs:
        if o is None:
            continue
        k = _key(o)
        if k in ins:
            raise OutputFileError(f"refusing to write {o}: it is also an input ({ins[k]}); choose another output name")
        for parent in Path(o).parents:
            if parent.exists():
                if not parent.is_dir():
                    raise OutputFileError(f"cannot write {o}: {parent} exists and is not a folder")
                break


#: The ``--force`` help text of every command that writes files.
FORCE_HELP = ("replace existing files at the output paths even when they are not earlier outputs of this "
              "command (a file the command reads is never replaced)")


def add_force_argument(parser) -> None:
    """Add ``--force`` (:data:`FORCE_HELP`) to a command's parser."""
    parser.add_argument("--force", action="store_true", help=FORCE_HELP)


def input_files(paths: Iterable[str | os.PathLike | None]) -> list[str]:
    """``paths`` with every folder expanded to the files in it (for :func:`check_outputs`)."""
    out: list[str] = []
    for p in paths:
        if p is None:
            continue
        q = Path(p)
        if q.is_dir():
            try:
                out += [str(f) for f in q.iterdir() if f.is_file()]
            except OSError:
                pass
        else:
            out.append(str(q))
    return out


def check_replaceable(path: str | os.PathLike, formats: Iterable[str], force: bool = False,
                      what: str = "output") -> None:
    """Refuse to replace an existing JSON file that is not an earlier output of the same kind.

    Outputs are replaced by default when they are what this command writes (a JSON whose
    ``format`` is one of ``formats``); an existing JSON of another kind (a target, detections,
    a file runecal did not write) next to an output set is kept unless ``force``.

    Raises
    ------
    OutputFileError
    """
    from .errors import OutputFileError

    p = Path(path)
    if force or not p.exists() or p.suffix.lower() != ".json":
        return
    if p.is_dir():
        raise OutputFileError(f"cannot write {what} {p}: it is a folder")
    try:
        with open(p, "r", encoding="utf-8") as f:
            fmt = json.load(f).get("format")
    except (OSError, ValueError, AttributeError, RecursionError):
        fmt = None
    formats = tuple(formats)
    if fmt not in formats:
        kind = f"a {fmt} file" if isinstance(fmt, str) else "not a file runecal wrote"
        raise OutputFileError(f"refusing to replace {p} ({kind}; this {what} writes {formats[0]}): "
                              "choose another output name, or pass --force")


# ------------------------------------------------------------------------------------------
# Output sets
# ------------------------------------------------------------------------------------------

Writer = Union[bytes, str, Callable[[Path], Any]]


class OutputSet:
    """Files written together: each to a temporary beside its destination, then all renamed.

    Usage::

        with OutputSet() as out:
            out.add("cam.yaml", lambda tmp: write_camera(tmp, cam))
            out.add("cam.json", json_text(d))
            out.add_folder("report", lambda tmp_dir: write_report(result, tmp_dir))
            written = out.commit()

    A writer is ``bytes``, ``str`` (UTF-8) or a callable given the temporary path to create.
    ``add_folder``'s writer fills a temporary folder; each file it leaves there is renamed to
    the same relative path under the destination folder (files already there and not written
    again are kept). Leaving the ``with`` block without :meth:`commit` (an exception, Ctrl-C,
    SIGTERM) removes every temporary and leaves the previous outputs as they were.

    :meth:`commit` renames in the order added; if a rename fails (a full disk, a permission
    changed meanwhile) it raises :class:`runecal.errors.OutputFileError` naming the files
    already replaced and the one that failed.
    """

    def __init__(self) -> None:
        self._files: list[tuple[Path, Path]] = []  # (tmp, destination)
        self._dirs: list[Path] = []
        self._committed = False

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    def _new_tmp(self, dest: Path, tag: str = "") -> Path:
        ensure_folder(dest.parent)
        tmp = _tmp_name(dest, tag)
        _live.add(str(tmp))
        return tmp

    def add(self, path: str | os.PathLike, writer: Writer) -> Path:
        """Write ``path``'s content to its temporary now; returns the destination path."""
        dest = Path(path)
        if dest.is_dir():
            from .errors import OutputFileError

            raise OutputFileError(f"cannot write {dest}: it is a folder")
        tmp = self._new_tmp(dest)
        self._files.append((tmp, dest))
        if isinstance(writer, bytes):
            tmp.write_bytes(writer)
        elif isinstance(writer, str):
            tmp.write_bytes(writer.encode("utf-8"))
        else:
            writer(tmp)
        if not tmp.exists():
            raise RuntimeError(f"the writer of {dest} wrote nothing")
        _chmod_default(tmp)
        return dest

    def add_folder(self, folder: str | os.PathLike, writer: Callable[[Path], Any]) -> Any:
        """Fill a temporary folder with ``writer(tmp_dir)``; its files go under ``folder`` on commit.

        Returns what ``writer`` returned, with paths inside ``tmp_dir`` mapped to ``folder``.
        """
        dest = Path(folder)
        if dest.exists() and not dest.is_dir():
            from .errors import OutputFileError

            raise OutputFileError(f"cannot write the folder {dest}: it exists and is not a folder")
        tmp = self._new_tmp(dest, "dir-")
        tmp.mkdir()
        self._dirs.append(tmp)
        ret = writer(tmp)
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                self._files.append((f, dest / f.relative_to(tmp)))
        if isinstance(ret, (str, Path)) and Path(ret).is_relative_to(tmp):
            ret = dest / Path(ret).relative_to(tmp)
        return ret

    @property
    def destinations(self) -> list[Path]:
        return [d for _, d in self._files]

    def commit(self) -> list[str]:
        """Rename every temporary onto its destination; returns the destinations (as str)."""
        from .errors import OutputFileError

        done: list[str] = []
        for tmp, dest in self._files:
            try:
                if dest.parent != tmp.parent:
                    ensure_folder(dest.parent)
                os.replace(tmp, dest)
            except OSError as e:
                self.discard()
                have = f"; already replaced: {', '.join(done)}" if done else "; no file was replaced"
                raise OutputFileError(f"could not rename the new {dest} into place ({e.strerror or e}){have}") from None
            _live.discard(str(tmp))
            done.append(str(dest))
        self._committed = True
        self.discard()
        return done

    def discard(self) -> None:
        """Remove every temporary still present (the destinations are untouched)."""
        for tmp, _ in self._files:
            if tmp.exists():
                try:
                    tmp.unlink()
                except OSError:
                    pass
            _live.discard(str(tmp))
        for d in self._dirs:
            shutil.rmtree(d, ignore_errors=True)
            _live.discard(str(d))
        self._files = [] if self._committed else self._files
        self._dirs = []
