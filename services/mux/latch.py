"""The e-stop latch on disk, so that it survives a mux restart.

The mux writes the file (atomically: a temporary file, fsync, rename) before a latch takes effect,
and again when it is released; a mux that starts reads it and starts latched when it says so. A
file that exists but cannot be read or parsed counts as latched (fail-safe: release it through the
mux's parameters, which rewrites it). A missing file is "never latched".

Where: ``$WF_STATE_DIR`` (the launcher's or the container's setting), else
``$XDG_STATE_HOME/wallfollow``, else ``~/.local/state/wallfollow``; one file per car and zenoh
network, ``mux-estop-<car>-<digest of the connect endpoints>.json``, so two stacks on one host that
share a car name but not a network (the tests, an evaluation next to a live run) do not share a latch.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from pathlib import Path

from services.runtime.zenoh_config import ZenohSettings


def state_dir() -> Path:
    if os.environ.get("WF_STATE_DIR"):
        return Path(os.environ["WF_STATE_DIR"])
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(base) / "wallfollow"


def latch_path(settings: ZenohSettings) -> Path:
    car = re.sub(r"[^A-Za-z0-9_.-]", "_", settings.car) or "_"
    digest = hashlib.sha1(json.dumps(sorted(settings.connect)).encode()).hexdigest()[:10]
    return state_dir() / f"mux-estop-{car}-{digest}.json"


class LatchFile:
    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def load(self) -> tuple[bool, str]:
        """(latched, why) from the file."""
        try:
            raw = self.path.read_text()
        except FileNotFoundError:
            return False, "no latch file"
        except OSError as exc:
            return True, f"latch file {self.path} unreadable ({exc}): starting latched"
        try:
            data = json.loads(raw)
            latched = data["estop_latched"]
            if not isinstance(latched, bool):
                raise TypeError("estop_latched is not a boolean")
        except (ValueError, KeyError, TypeError) as exc:
            return True, f"latch file {self.path} unparsable ({exc}): starting latched"
        return latched, f"latch file {self.path}: {'latched' if latched else 'released'}"

    def save(self, latched: bool, why: str) -> None:
        """Write the state; raises OSError when it cannot."""
        self.path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        data = json.dumps({"estop_latched": latched, "why": why, "wall_time": time.time(), "pid": os.getpid()})
        with open(tmp, "w") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
