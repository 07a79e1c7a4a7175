"""Atomic file writes: a file is either absent or complete, never half-written.

Each writer writes to a unique temporary name in the same folder, then ``os.replace``-s it
onto the final name (atomic on POSIX), so an interrupted job leaves no corrupt file behind.
"""

from __future__ import annotations

import io
import json
import os
import signal
import tempfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from simdepth.errors import SimdepthError


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj) -> None:
    atomic_write_text(path, json.dumps(obj, indent=1, sort_keys=False) + "\n")


def atomic_write_png(path: str | Path, rgb: np.ndarray, compression: int = 1) -> None:
    """Write an RGB uint8 image as PNG (``compression`` 0-9; 1 is fast and still lossless)."""
    ok, buf = cv2.imencode(
        ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, compression]
    )
    if not ok:
        raise OSError(f"could not encode PNG for {path}")
    atomic_write_bytes(path, buf.tobytes())


def atomic_write_npy(path: str | Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """The lines of a Markdown table: ``header``, the rule, one line per row of cells."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def read_rgb(path: str | Path) -> np.ndarray:
    """Read an image file as RGB uint8 ``(H, W, 3)``; a clear error names a missing or corrupt file."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:  # FileNotFoundError is an OSError: callers catching either see it
        raise FileNotFoundError(f"cannot read image {path} (missing or corrupt)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class FolderLocked(SimdepthError, RuntimeError):
    """Another live process holds the lock of a run folder."""


class RunLock:
    """An exclusive lock on a run folder: the file ``.lock`` holding the holder's pid and host,
    created atomically (``O_EXCL``) and removed on exit. A lock whose process is gone (a kill,
    a crash) is stale and taken over; one held by a live process on this host is refused.

        with RunLock(out, "train-depth"):
            ...  # the only writer of ``out``
    """

    def __init__(self, folder: str | Path, command: str) -> None:
        self.path = Path(folder) / ".lock"
        self.command = command
        self._held = False

    def _holder(self) -> dict | None:
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    def acquire(self) -> None:
        import socket

        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.command}
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = self._holder() or {}
                if _alive(holder, me["host"]):
                    raise FolderLocked(
                        f"{self.path.parent} is in use by {holder.get('command', 'simdepth')} "
                        f"(pid {holder.get('pid')} on {holder.get('host')}): wait for it to "
                        "finish or stop it, or choose another --out"
                    ) from None
                self.path.unlink(missing_ok=True)  # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(me, f)
            self._held = True
            return
        raise FolderLocked(f"could not lock {self.path.parent}: another process keeps taking it")

    def release(self) -> None:
        if self._held:
            holder = self._holder() or {}
            if holder.get("pid") == os.getpid():
                self.path.unlink(missing_ok=True)
            self._held = False

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _alive(holder: dict, host: str) -> bool:
    """Whether a lock's holder still runs: a pid on another host counts as alive (it cannot
    be checked from here); a missing or unreadable lock body as gone."""
    pid = holder.get("pid")
    if not isinstance(pid, int):
        return False
    if holder.get("host") != host:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(folder: str | Path, names: tuple[str, ...]) -> list[Path]:
    """Delete the temporary files the atomic writers above leave when killed mid-write
    (``.NAME.<random>.tmp`` beside ``NAME``), for the given file ``names`` only; returns them.

    Call it only while holding the folder's :class:`RunLock`: a live writer's temporary file
    would otherwise go."""
    removed = []
    for name in names:
        for tmp in Path(folder).glob(f".{name}.*.tmp"):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def check_writable(folder: str | Path, option: str = "--out") -> None:
    """Raise ``OSError`` naming ``option`` unless files can be created in ``folder`` (or, when
    it does not exist yet, in its nearest existing parent): checked before a command works,
    so that it does not fail only when it writes its results. Nothing is left behind."""
    path = Path(folder)
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise OSError(f"{option} {folder}: {probe} is a file, not a folder")
    try:
        tempfile.TemporaryFile(dir=probe, prefix=".simdepth-write-test-").close()
    except OSError as err:
        raise OSError(
            f"{option} {folder}: cannot write in {probe} ({err.strerror or err}); choose a "
            "writable folder"
        ) from None


class StopSignals:
    """While active, SIGINT and SIGTERM only set ``signum``: the loop saves and stops at the
    end of the step. A second signal acts at once (the default handlers are back)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict = {}

    def _handle(self, signum, frame) -> None:
        self.signum = signum
        for s, h in self._old.items():
            signal.signal(s, h)

    def __enter__(self) -> StopSignals:
        import threading

        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}

    @staticmethod
    def ignore_in_worker(worker_id: int = 0) -> None:
        """A worker process's start (a DataLoader's ``worker_init_fn``): SIGINT and SIGTERM are
        left to the process that holds the ``StopSignals``.

        Ctrl-C reaches every process of the terminal's group, and ``pkill -f`` matches workers
        forked with the parent's command line as well. A worker that died of the signal would
        make its parent fail (PyTorch's "DataLoader worker is killed") instead of saving and
        stopping at the end of its step; ignoring them, the parent stops cleanly and shuts its
        workers down as it always does. SIGKILL still ends a worker."""
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
