"""Record to MCAP from the page: one recording at a time, by the project's own recorder.

``services.recorder.record.record`` (what ``wallfollow record`` runs: every ``wf/<car>/**``
sample, raw payloads plus the foxglove/ JSON mirrors) runs on a thread of its own, joining the
stack as a zenoh client of the dashboard's endpoint, as ``wallfollow record`` does, so the
dashboard's own session and threads never wait for the disk. Files go to ``$WF_RECORD_DIR``,
else ``out/recordings/`` of the checkout (git-ignored; where ``wallfollow evaluate --record``
writes too), named after the car and the UTC start time.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from services.recorder.record import RecordStats, record
from services.runtime.zenoh_config import ZenohSettings

RECORD_DIR_ENV = "WF_RECORD_DIR"
DEFAULT_DIR = Path(__file__).resolve().parents[1] / "out" / "recordings"
MAX_DOWNLOAD_BYTES = 256 * 1024 * 1024
"""A finished recording larger than this is not sent through the page's websocket (copy it from
its path instead): the download is held in memory on both ends."""
STOP_WAIT_S = 5.0
"""Stop waits this long for the recorder to flush and close the file."""
RECORDER_MODE = "client"
"""The recorder's session joins the dashboard's endpoint as a zenoh client, like ``wallfollow
record`` (wallfollow/cli.py OBSERVER_MODE): the endpoint already knows every service."""


class RecordingError(RuntimeError):
    """A recording that cannot start, stop or be downloaded; the text says why."""


def recordings_dir(env: dict[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    return Path(env[RECORD_DIR_ENV]) if env.get(RECORD_DIR_ENV) else DEFAULT_DIR


def recording_name(car: str, wall_time_s: float) -> str:
    """``dashboard_<car>_<UTC yyyymmdd-hhmmss>.mcap`` for a recording started at ``wall_time_s``
    (seconds since the epoch)."""
    return f"dashboard_{car}_{time.strftime('%Y%m%d-%H%M%S', time.gmtime(wall_time_s))}.mcap"


def progress_markdown(running: bool, elapsed_s: float, counts: dict[str, int], path: Path | None, error: str = "") -> str:
    """The panel's text: elapsed seconds and messages so far while recording, the file after."""
    total = sum(counts.values())
    if error:
        return f"**⚠ recording failed:** {error}"
    if running:
        return f"**● recording** {elapsed_s:.1f} s · {total} messages on {len(counts)} keys  \n`{path}`"
    if path is None:
        return "_not recording_"
    return f"recorded {total} messages in {elapsed_s:.1f} s  \n`{path}`"


@dataclass
class Status:
    running: bool
    path: Path | None
    elapsed_s: float
    counts: dict[str, int]
    error: str = ""

    def markdown(self) -> str:
        return progress_markdown(self.running, self.elapsed_s, self.counts, self.path, self.error)


class PageRecorder:
    """At most one recording of the dashboard's car at a time (any operator may stop it).

    Args:
        settings: the dashboard's zenoh settings (the recorder opens its own client session).
        directory: where the files go (``recordings_dir()``).
        record_fn: the recorder (``services.recorder.record.record``; a test may pass its own).
    """

    def __init__(self, settings: ZenohSettings, directory: Path, record_fn: Callable[..., RecordStats] = record,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = dataclasses.replace(settings, mode=RECORDER_MODE)
        self.directory = directory
        self._record = record_fn
        self._clock = clock
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._path: Path | None = None
        self._started: float | None = None
        self._ended: float | None = None
        self._counts: dict[str, int] = {}
        self._error = ""
        self._done: Path | None = None
        """The last recording that finished without error."""

    def start(self, car: str | None = None) -> Path:
        """Start recording ``car`` (default: the settings' car) into a new file; RecordingError
        while one runs or the folder cannot be made."""
        settings = self.settings if car is None else dataclasses.replace(self.settings, car=car)
        with self._lock:
            if self._thread is not None and self._thread.is_alive():
                raise RecordingError(f"already recording into {self._path}")
            try:
                self.directory.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise RecordingError(f"cannot create {self.directory}: {exc}") from None
            path = self.directory / recording_name(settings.car, time.time())
            n = 1
            while path.exists():
                path = path.with_name(f"{path.stem.rsplit('~', 1)[0]}~{n}.mcap")
                n += 1
            self._path, self._started, self._ended, self._counts, self._error = path.resolve(), None, None, {}, ""
            self._stop = threading.Event()
            self._thread = threading.Thread(target=self._run, args=(settings, self._path, self._stop), name="dashboard-record", daemon=True)
            self._thread.start()
            return self._path

    def _run(self, settings: ZenohSettings, path: Path, stop: threading.Event) -> None:
        def seen(counts: dict[str, int]) -> bool:
            snapshot = dict(counts)  # the recorder's thread owns the dict; copy it here, on that thread
            with self._lock:
                self._counts = snapshot
            return False

        def started() -> None:
            with self._lock:
                self._started = self._clock()

        try:
            stats = self._record(settings, str(path), stop=stop, until=seen, on_start=started)
            with self._lock:
                self._counts = dict(stats.counts)
                self._done = path
        except Exception as exc:  # the page says what went wrong; the dashboard keeps serving
            with self._lock:
                self._error = f"{type(exc).__name__}: {exc}"
        finally:
            with self._lock:
                self._ended = self._clock()

    def stop(self) -> Path:
        """Stop and wait for the file to be closed; the path of the recording."""
        with self._lock:
            thread, path = self._thread, self._path
            if thread is None or not thread.is_alive():
                raise RecordingError("not recording")
            self._stop.set()
        thread.join(STOP_WAIT_S)
        if thread.is_alive():
            raise RecordingError(f"the recorder did not close {path} within {STOP_WAIT_S:.0f} s (it still may)")
        with self._lock:
            if self._error:
                raise RecordingError(self._error)
        assert path is not None
        return path

    def status(self) -> Status:
        with self._lock:
            running = self._thread is not None and self._thread.is_alive()
            if self._started is None:
                elapsed = 0.0
            else:
                elapsed = (self._ended if self._ended is not None else self._clock()) - self._started
            return Status(running, self._path, max(0.0, elapsed), dict(self._counts), self._error)

    def download(self) -> tuple[str, bytes]:
        """(file name, content) of the last finished recording, for the page to send."""
        with self._lock:
            path = self._done
        if path is None:
            raise RecordingError("no finished recording yet")
        try:
            size = path.stat().st_size
            if size > MAX_DOWNLOAD_BYTES:
                raise RecordingError(f"{path} is {size / 2**20:.0f} MiB, more than the page sends "
                                     f"({MAX_DOWNLOAD_BYTES / 2**20:.0f} MiB); copy it from there")
            return path.name, path.read_bytes()
        except OSError as exc:
            raise RecordingError(f"cannot read {path}: {exc}") from None

    def close(self) -> None:
        """The dashboard stops: end a running recording so the file is complete."""
        with self._lock:
            thread = self._thread
            self._stop.set()
        if thread is not None and thread.is_alive():
            thread.join(STOP_WAIT_S)
