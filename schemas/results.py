"""Evaluation results: what `wallfollow eval` writes to results.json (validated on read).

Format 2 (this one) adds pass/fail beside the score: ``passed`` and the reasons in ``failures``,
the suite's ``floor``, samples with unknown truth, the lockstep timeout, and where each run's
trajectory, logs and recording were written. Format 1 files (no ``format`` key) still load: their
new fields take the defaults below and ``passed`` is None (not judged).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

FORMAT = 2
"""The results.json format `wallfollow eval` writes; `compare` reads this one and every older one."""


class ScenarioScore(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="constants")

    scenario: str
    suite: str = ""
    controller: str
    params: dict = Field(default_factory=dict, description="controller, perception and safety parameters used")
    score: float = Field(ge=0.0, le=1.0, description="the report's 1 / (1 + (alpha * l)^2) over the samples with known truth")
    alpha: float = 1.0
    mean_abs_error: float = Field(description="l: mean |true wall distance - desired| over the trial (m)")
    max_abs_error: float
    mit_error: float = Field(description="MIT harness: mean | mean|y| of side points with 0<x<1.5 m - desired | (m)")
    reached_end: bool
    end_reason: str = ""
    sim_time: float = Field(description="simulated seconds until the end condition or the time limit")
    wall_time: float = Field(description="wall-clock seconds the run took")
    collisions: int
    safety_stops: int = Field(description="number of times the safety controller started a stop")
    lockstep_misses: int = 0
    distance_travelled: float = 0.0
    report_score: float | None = Field(None, description="the lab report's score for the same task and speed")
    # --- format 2 ---
    passed: bool | None = Field(None, description="reached its end (or the expected stop), no collision, no error, "
                                "score >= floor; None in format-1 files (not judged)")
    failures: list[str] = Field(default_factory=list, description="why the run failed, one reason per entry")
    floor: float | None = Field(None, description="the least score that passes (the suite's floor)")
    expect: str = Field("end", description="'end': the run must reach its end condition; 'stop': it must end held by safety")
    samples: int = Field(0, description="ground-truth samples in the trajectory")
    unknown_truth: int = Field(0, description="samples whose true wall distance is unknown (no wall within 20 m on the "
                               "followed side); left out of the score's mean and counted here")
    error: str = Field("", description="the run itself failed (timeout, crash, services not up): the exception")
    restarts: dict[str, int] = Field(default_factory=dict, description="across processes: services that died and were restarted")
    trajectory: str = Field("", description="path of the saved trajectory, relative to results.json")
    logs: str = Field("", description="folder of the per-service logs, relative to results.json")
    recording: str = Field("", description="MCAP of the topics (--record), relative to results.json")
    recorded_scans: int | None = Field(None, description="--record: scans in the MCAP; fewer than ``samples`` when zenoh "
                                       "dropped some on the way to the recorder (the run itself is lockstep, the recording is not)")
    # --- added in format 2 (older files load with the defaults) ---
    holds: int = Field(0, description="safety holds: runs of scans standing still (|speed| < 0.05 m/s) under safety's stop")
    longest_hold: float = Field(0.0, description="the longest safety hold, s of scan time")
    recoveries: int = Field(0, description="recovery attempts: runs of scans driven under the recovery input")
    moving_share: float = Field(0.0, description="share of the scans with |speed| >= 0.05 m/s")
    endurance: dict[str, float] = Field(default_factory=dict, description="the suite's endurance limits the run was "
                                        "judged on (max_hold_s, min_moving_share); empty: none")


class EvalResults(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="constants")

    format: int = Field(1, description="results.json format; absent in format-1 files")
    mode: str = Field(description="'processes' (services over zenoh) or 'in-process'")
    results: list[ScenarioScore]
    wall_time: float
    lockstep_timeout: float | None = Field(None, description="across processes: the wall-clock wait for each scan's answer (s)")
    jobs: int = 1
    laws: list[str] = Field(default_factory=list, description="--laws: every run once per control law, in this order; "
                            "each result's ``controller`` says which (empty: one law, the scenarios' own)")

    @property
    def failed(self) -> list[ScenarioScore]:
        return [r for r in self.results if r.passed is False]
