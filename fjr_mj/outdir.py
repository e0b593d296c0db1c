"""The ``--out`` folder of ``fjr-mj run``: atomic writes, a lock, a manifest, a journal.

Every file is written to a temporary name in the folder, then renamed, so a reader sees
either the old file or the new one. The folder's own state lives in ``DIR/.fjr_mj/``: the
``lock`` of the one process writing, ``manifest.json`` (the owning scenario, its runs and
their hashes, the files it writes: only those are ever removed) and ``journal.jsonl`` (one
line per finished run, what ``--resume`` keeps). More: docs/design.md, section 'The output
folder'.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar

from fjr_mj.errors import FjrError

__all__ = [
    "OutputError",
    "OutputWriteError",
    "atomic_write",
    "atomic_write_text",
    "atomic_path",
    "OutputFolder",
    "Plan",
    "STATE_DIR",
    "TMP_PREFIX",
    "stage_write",
    "commit_staged",
    "check_path_limits",
    "record_outputs",
]

STATE_DIR = ".fjr_mj"
TMP_PREFIX = ".fjr_mj-tmp-"
#: Characters of a file's stem kept in its temporary name (the rest only identifies it).
TMP_STEM_CHARS = 32
#: Bytes of a name, and of a whole path, where the file system does not say (Linux's
#: NAME_MAX and PATH_MAX).
NAME_MAX, PATH_MAX = 255, 4096
#: Bytes left in a path for what fjr-mj writes inside ``--out``: a file name of NAME_MAX
#: bytes under ``.fjr_mj/``.
INSIDE_BYTES = NAME_MAX + len(STATE_DIR) + 2
MANIFEST_FORMAT = 1
#: Files a scenario writes in DIR besides one ``<id>.npz`` per run.
FIXED_OUTPUTS = ("summary.json", "errors.log", "recording.rrd")
DONE_STATUSES = ("completed", "diverged")
#: Journal statuses of runs that did not finish: ``--resume`` simulates them again.
UNFINISHED = ("failed", "not run")
#: The keys of a journal entry (one line of ``journal.jsonl``).
ENTRY_KEYS = ("id", "hash", "status", "reason", "metrics")
#: ``(run id, hash, npz path, verified meta) -> journal entry or None``: see OutputFolder.plan.
_Paths = TypeVar("_Paths", bound="Sequence[str | Path]")
Rebuild = Callable[[str, str, Path, dict[str, Any]], "dict[str, Any] | None"]


class OutputError(FjrError):
    """``--out`` cannot be used: not writable, too little room, owned by another scenario,
    or another process is writing there (exit status 2, nothing simulated)."""


class OutputWriteError(Exception):
    """Writing into ``--out`` failed during the sweep (e.g. the disk filled up)."""

    def __init__(self, path: str | Path, err: OSError) -> None:
        self.path = Path(path)
        self.errno = err.errno
        self.strerror = err.strerror or str(err)
        super().__init__(f"cannot write {self.path.name}: {self.strerror}")


_UMASK: int | None = None


def _file_mode() -> int:
    """0o666 less the umask: the mode ``open()`` would give (mkstemp's files are 0o600)."""
    global _UMASK
    if _UMASK is None:
        try:  # Linux: read it without changing it
            with open("/proc/self/status") as f:
                _UMASK = next(int(ln.split()[1], 8) for ln in f if ln.startswith("Umask:"))
        except (OSError, StopIteration, ValueError):
            _UMASK = os.umask(0)
            os.umask(_UMASK)
    return 0o666 & ~_UMASK


def _temp_beside(path: Path) -> str:
    """A new empty temporary file beside ``path`` (``TMP_PREFIX`` name, the mode ``open()``
    would give)."""
    suffix = "".join(path.suffixes[-1:])
    # the stem cut to TMP_STEM_CHARS: a file name that fits the file system keeps fitting
    # with the prefix and mkstemp's random part added
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f"{TMP_PREFIX}{path.stem[:TMP_STEM_CHARS]}-", suffix=suffix, dir=path.parent
        )
        if hasattr(os, "fchmod"):
            os.fchmod(fd, _file_mode())
        os.close(fd)
    except OSError as e:
        raise OutputWriteError(path, e) from None
    return tmp


@contextlib.contextmanager
def atomic_path(path: str | Path, *, rename: bool = True) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; renamed onto ``path`` when the block ends
    without an exception (kept under its temporary name with ``rename=False``), removed
    otherwise. OSErrors become :class:`OutputWriteError`."""
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield Path(tmp)
        if rename:
            os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise OutputWriteError(path, e) from None
    except BaseException:
        _unlink(tmp)
        raise


def atomic_write(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """Write ``path`` atomically: ``write(f)`` fills a temporary file, renamed when done."""
    return commit_staged(stage_write(path, write), path)


def stage_write(path: str | Path, write: Callable[[IO[bytes]], Any]) -> Path:
    """The first half of :func:`atomic_write`, for another process to finish: ``write(f)``
    fills a temporary file beside ``path``, whose name is returned (not renamed; removed if
    the write fails). :func:`commit_staged` renames it; a folder's :meth:`OutputFolder.close`
    removes any left behind."""
    with atomic_path(path, rename=False) as tmp:
        with open(tmp, "wb") as f:
            write(f)
    return tmp


def commit_staged(tmp: str | Path, path: str | Path) -> Path:
    """Rename a :func:`stage_write` file onto ``path`` (atomic on one filesystem)."""
    try:
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise OutputWriteError(Path(path), e) from None
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    """:func:`atomic_write` of UTF-8 text."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda f: f.write(data))


def check_path_limits(path: str | Path, what: str = "--out") -> None:
    """Raise :class:`OutputError` unless ``path`` can be a folder here: each name in it
    encodable and at most the file system's NAME_MAX bytes, and the whole (absolute) path
    short enough that the files written inside still fit PATH_MAX (:data:`INSIDE_BYTES`).
    Nothing is created."""
    p = Path(path)
    try:
        names = [os.fsencode(n) for n in p.parts]
        whole = len(os.fsencode(os.path.abspath(p)))
    except (UnicodeEncodeError, ValueError) as e:
        raise OutputError(f"{what} {p!r}: not a valid file name here ({e})") from None
    name_max, path_max = _limits(p)
    for n in names:
        if len(n) > name_max:
            shown = n[:40].decode(errors="replace")
            raise OutputError(
                f"{what}: the name {shown}... is {len(n)} bytes long; this file system allows "
                f"at most {name_max} bytes per name"
            )
    if whole + INSIDE_BYTES > path_max:
        raise OutputError(
            f"{what}: the path is {whole} bytes long; the files written inside it must stay "
            f"under this file system's {path_max}-byte limit, so it may be at most "
            f"{path_max - INSIDE_BYTES} bytes"
        )


def _limits(p: Path) -> tuple[int, int]:
    """(NAME_MAX, PATH_MAX) of the file system holding ``p``'s nearest existing folder."""
    here = Path(os.path.abspath(p))
    for cand in (here, *here.parents):
        try:
            if not cand.is_dir():
                continue
            return os.pathconf(cand, "PC_NAME_MAX"), os.pathconf(cand, "PC_PATH_MAX")
        except (OSError, ValueError, AttributeError):  # too long to stat, or not POSIX
            continue
    return NAME_MAX, PATH_MAX


def _unlink(path: str | Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


@dataclass
class Plan:
    """What :meth:`OutputFolder.plan` decided: the runs kept and the files to remove."""

    kept: dict[str, dict[str, Any]] = field(default_factory=dict)
    remove: list[str] = field(default_factory=list)
    previous: str | None = None  # the scenario found there (None: none)
    freed_bytes: int = 0
    notices: list[str] = field(default_factory=list)  # one line per file not kept, and why


class OutputFolder:
    """An ``--out`` folder, locked for as long as it is open::

    with OutputFolder("out") as folder:      # created; OutputError if locked by another
        plan = folder.plan("name", runs, resume=True)
        ...
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.state = self.path / STATE_DIR
        self._lock: Any = None
        self._journal: IO[str] | None = None

    # -- opening ---------------------------------------------------------------------------

    def __enter__(self) -> OutputFolder:
        self.open()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def open(self) -> None:
        """Create the folder, take its lock, remove temporary files a crash left behind.

        Raises:
            OutputError: it cannot be created or written, or another process holds the lock.
        """
        from filelock import FileLock, Timeout

        where = f"--out {self.path}"
        check_path_limits(self.path)
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{where}: exists and is not a folder")
        try:
            self.state.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"{where}: cannot create the folder: {e.strerror or e}") from None
        lock = FileLock(str(self.state / "lock"), timeout=0)
        try:
            lock.acquire()
        except Timeout:
            raise OutputError(
                f"{where}: another fjr-mj process is writing into this folder (its lock "
                f"{self.state / 'lock'} is held); wait for it, or choose another --out"
            ) from None
        except OSError as e:
            raise OutputError(f"{where}: cannot take its lock: {e.strerror or e}") from None
        self._lock = lock
        self._remove_temporary()

    def _remove_temporary(self) -> None:
        for p in list(self.path.glob(TMP_PREFIX + "*")) + list(self.state.glob(TMP_PREFIX + "*")):
            _unlink(p)

    def close(self) -> None:
        """Close the journal, remove temporary files left in the folder (files staged by
        worker processes that were stopped before their runs were recorded), and release the
        lock."""
        if self._journal is not None:
            with contextlib.suppress(OSError):
                self._journal.close()
            self._journal = None
        if self._lock is not None:
            self._remove_temporary()
            with contextlib.suppress(OSError):
                self._lock.release()
            self._lock = None

    # -- checks ----------------------------------------------------------------------------

    def check_writable(self, need_bytes: int, freed_bytes: int = 0) -> None:
        """Raise :class:`OutputError` unless a file can be written here and the disk has
        ``need_bytes`` free (counting ``freed_bytes`` that will be removed first)."""
        where = f"--out {self.path}"
        try:
            fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + "probe-", dir=self.path)
            try:
                os.write(fd, b"fjr_mj")
            finally:
                os.close(fd)
                _unlink(tmp)
        except OSError as e:
            raise OutputError(f"{where}: cannot write here: {e.strerror or e}") from None
        try:
            free = shutil.disk_usage(self.path).free
        except OSError:  # pragma: no cover - unknown: let the writes tell
            return
        if free + freed_bytes < need_bytes:
            raise OutputError(
                f"{where}: too little room: the outputs need about {_mb(need_bytes)}, "
                f"{_mb(free + freed_bytes)} free"
            )

    # -- manifest --------------------------------------------------------------------------

    def manifest(self) -> dict[str, Any] | None:
        """The manifest, or None when there is none.

        Raises:
            OutputError: there is one but it cannot be read.
        """
        p = self.state / "manifest.json"
        if not p.exists():
            return None
        try:
            m = json.loads(p.read_text(encoding="utf-8"))
            if not isinstance(m, dict) or not isinstance(m.get("scenario"), str):
                raise ValueError("not a manifest object")
            files = m.get("files", [])
            if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
                raise ValueError("its 'files' is not a list of file names")
            return m
        except (OSError, ValueError, RecursionError) as e:
            raise OutputError(
                f"--out {self.path}: its manifest {p} is unreadable ({e}); choose another "
                "--out, or remove the folder"
            ) from None

    def _listed(self, m: dict[str, Any]) -> list[str]:
        names = [str(f) for f in m.get("files", [])]
        return [n for n in names if _inside_name(n) and self._stays_inside(n)]

    def _stays_inside(self, n: str) -> bool:
        """Whether DIR/n is inside DIR once links are followed (a linked sub-folder is left)."""
        if "/" not in n:
            return True
        try:
            return (self.path / n).resolve().parent.is_relative_to(self.path.resolve())
        except (OSError, RuntimeError):
            return False

    def _unrecorded_outputs(self) -> list[str]:
        found = [n for n in FIXED_OUTPUTS if (self.path / n).exists()]
        found += sorted(p.name for p in self.path.glob("*.npz"))
        return found

    def plan(
        self,
        name: str,
        runs: Sequence[tuple[str, str]],
        *,
        resume: bool = False,
        overwrite: bool = False,
        rebuild: Rebuild | None = None,
    ) -> Plan:
        """Decide, without changing anything, which runs are kept and which files go.

        Args:
            name: the scenario to write.
            runs: its (run id, run hash) pairs.
            resume: keep the finished runs of the same scenario whose hash is unchanged and
                whose npz verifies (:mod:`fjr_mj.resume`); ``Plan.notices`` says which were
                not, and why.
            overwrite: replace another scenario's outputs (only the files its manifest lists).
            rebuild: ``(run id, hash, npz path, verified meta) -> journal entry or None``,
                for a run whose npz verifies but whose journal entry is missing or malformed
                (:func:`fjr_mj.resume.rebuilder`); None: such runs are simulated again.

        Raises:
            OutputError: the folder holds another scenario's outputs (or outputs no manifest
                records) and ``overwrite`` is not set.
        """
        where = f"--out {self.path}"
        m = self.manifest()
        out = Plan()
        if m is None:
            found = self._unrecorded_outputs()
            if found and not overwrite:
                shown = ", ".join(found[:3]) + (
                    f" and {len(found) - 3} more" if len(found) > 3 else ""
                )
                raise OutputError(
                    f"{where}: holds outputs that no fjr-mj manifest records ({shown}); choose "
                    "another --out, or add --overwrite to write over files of the same names"
                )
            return out
        out.previous = m["scenario"]
        listed = self._listed(m)
        if m["scenario"] != name:
            if not overwrite:
                raise OutputError(
                    f"{where}: holds the outputs of scenario {m['scenario']!r}, not {name!r}; "
                    "choose another --out, or add --overwrite to replace them (it removes only "
                    "the files that folder's manifest lists)"
                )
        elif resume:
            out.kept, out.notices = self._verified(runs, rebuild)
        keep = {f"{rid}.npz" for rid in out.kept}
        out.remove = [n for n in listed if n not in keep and (self.path / n).is_file()]
        out.freed_bytes = sum(_size(self.path / n) for n in out.remove)
        return out

    def apply(
        self,
        plan: Plan,
        name: str,
        runs: Sequence[tuple[str, str]],
        scenario_hash: str,
        files: Iterable[str],
    ) -> None:
        """Remove what the plan removes, write the new manifest, restart the journal with the
        kept runs.

        Raises:
            OutputWriteError: a write failed.
        """
        for n in plan.remove:
            _unlink(self.path / n)
            _remove_empty_parents(self.path, n)
        from fjr_mj import __version__

        manifest = {
            "format": MANIFEST_FORMAT,
            "written_by": f"fjr_mj {__version__}",
            "scenario": name,
            "scenario_hash": scenario_hash,
            "runs": [{"id": rid, "hash": h} for rid, h in runs],
            "files": sorted(set(files)),
        }
        atomic_write_text(self.state / "manifest.json", json.dumps(manifest, indent=1) + "\n")
        lines = "".join(json.dumps(e, allow_nan=False) + "\n" for e in plan.kept.values())
        atomic_write_text(self.state / "journal.jsonl", lines)

    def record(self, names: Iterable[str]) -> None:
        """Add files written into DIR by other tools (``fjr-mj report``'s figures, ``fjr-mj
        front``'s files; paths relative to DIR, sub-folders allowed) to the manifest, so that
        ``--overwrite`` and a later run remove them too. No manifest: nothing to do.

        Raises:
            OutputError: the manifest is unreadable.
            OutputWriteError: the write failed.
        """
        m = self.manifest()
        if m is None:
            return
        new = {n for n in names if _inside_name(n)}
        if new <= set(m.get("files", [])):
            return
        m["files"] = sorted(set(m.get("files", [])) | new)
        atomic_write_text(self.state / "manifest.json", json.dumps(m, indent=1) + "\n")

    # -- journal ---------------------------------------------------------------------------

    def journal(self) -> dict[str, dict[str, Any]]:
        """The last journal entry of each run id (lines that do not parse are skipped)."""
        return self._read_journal()[0]

    def _read_journal(self) -> tuple[dict[str, dict[str, Any]], list[int]]:
        """(the last entry of each run id, the numbers of the lines that are no entry)."""
        p = self.state / "journal.jsonl"
        out: dict[str, dict[str, Any]] = {}
        bad: list[int] = []
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return out, bad
        for number, line in enumerate(text.splitlines(), 1):
            try:
                e = json.loads(line)
            except (ValueError, RecursionError):
                e = None  # a line cut short by a crash, or edited
            if isinstance(e, dict) and isinstance(e.get("id"), str):
                out[e["id"]] = e
            elif line.strip():
                bad.append(number)
        return out, bad

    def _verified(
        self, runs: Sequence[tuple[str, str]], rebuild: Rebuild | None
    ) -> tuple[dict[str, dict[str, Any]], list[str]]:
        """The runs ``--resume`` may keep (:mod:`fjr_mj.resume`), and a notice per file
        that is not kept although it claims a finished run."""
        from fjr_mj.resume import entry_problem, npz_problem

        journal, bad = self._read_journal()
        notices: list[str] = []
        if bad:
            shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "")
            notices.append(
                f"--resume: {self.state / 'journal.jsonl'}: {len(bad)} line(s) unreadable "
                f"(line {shown}; cut short by a crash, or edited): skipped"
            )
        kept: dict[str, dict[str, Any]] = {}
        for rid, h in runs:
            e = journal.get(rid)
            npz = self.path / f"{rid}.npz"
            if e is not None and (e.get("hash") != h or e.get("status") in UNFINISHED):
                continue  # changed since, or never finished: simulated again, as asked
            if e is None and not npz.is_file():
                continue  # not reached
            meta, why = npz_problem(npz, rid, h, e.get("status") if e is not None else None)
            if why is not None:
                notices.append(f"--resume: {npz.name}: {why}; simulating it again")
                continue
            detail = None if e is None else entry_problem(e)
            if e is not None and detail is None:
                kept[rid] = {k: e.get(k) for k in ENTRY_KEYS}  # type: ignore[union-attr]
                continue
            problem = "missing" if e is None else f"malformed ({detail})"
            entry = None if rebuild is None or meta is None else rebuild(rid, h, npz, meta)
            if entry is not None:
                kept[rid] = entry
                how = "rebuilt from its verified npz"
            else:
                how = "simulating it again"
            notices.append(f"--resume: {rid}: its journal entry is {problem}; {how}")
        return kept, notices

    def append_journal(self, entry: dict[str, Any]) -> None:
        """Append one finished run to the journal (flushed at once).

        Raises:
            OutputWriteError: the write failed.
        """
        p = self.state / "journal.jsonl"
        try:
            if self._journal is None:
                self._journal = open(p, "a", encoding="utf-8")
            self._journal.write(json.dumps(entry, allow_nan=False) + "\n")
            self._journal.flush()
        except OSError as e:
            raise OutputWriteError(p, e) from None


def record_outputs(out_dir: str | Path, paths: _Paths) -> _Paths:
    """Record in ``out_dir``'s manifest (if it has one) the files among ``paths`` that lie
    inside it (:meth:`OutputFolder.record`), holding its lock; files outside are not listed.
    Returns ``paths``.

    Raises:
        OutputError: the folder is locked by another process, or its manifest unreadable.
        OutputWriteError: the write failed.
    """
    base = Path(out_dir)
    if not (base / STATE_DIR / "manifest.json").is_file():
        return paths
    root = base.resolve()
    names = []
    for p in paths:
        try:
            rel = Path(p).resolve().relative_to(root)
        except (ValueError, OSError):
            continue  # written elsewhere: not this folder's to remove
        names.append(rel.as_posix())
    with OutputFolder(base) as folder:
        folder.record(names)
    return paths


def _inside_name(n: str) -> bool:
    """A relative path inside DIR made of plain names (no ``..``): what a manifest may list."""
    return bool(n) and "\\" not in n and all(_plain_name(part) for part in n.split("/"))


def _remove_empty_parents(base: Path, n: str) -> None:
    """Remove the sub-folders of DIR that held ``n`` once they are empty (user files keep
    theirs)."""
    parent = Path(n).parent
    while parent != Path("."):
        try:
            (base / parent).rmdir()
        except OSError:
            return
        parent = parent.parent


def _plain_name(n: str) -> bool:
    """A file name directly inside DIR (what a manifest may list; nothing else is removed)."""
    return bool(n) and n not in (".", "..") and "/" not in n and "\\" not in n and "\0" not in n


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return 0


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n < 1e9 else f"{n / 1e9:.2f} GB"


def is_disk_full(err: BaseException) -> bool:
    """Whether an error is the disk (or quota) filling up."""
    return getattr(err, "errno", None) in (errno.ENOSPC, errno.EDQUOT)
