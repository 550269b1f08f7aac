"""Small helpers shared by the benchmark scripts."""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    return p


def percentiles_ms(seconds: list[float] | np.ndarray) -> dict[str, float]:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"n": 0, "p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {"n": int(a.size), "p50_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def write_json(path: str | None, figures: dict) -> None:
    if path:
        figures = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine()}, "time": time.time(), **figures}
        Path(path).write_text(json.dumps(figures, indent=2))
        print(f"wrote {path}")
