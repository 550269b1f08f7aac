"""Evaluation results: what `wallfollow eval` writes to results.json (validated on read)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ScenarioScore(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="constants")

    scenario: str
    suite: str = ""
    controller: str
    params: dict = Field(default_factory=dict, description="controller, perception and safety parameters used")
    score: float = Field(ge=0.0, le=1.0, description="the report's 1 / (1 + (alpha * l)^2)")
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


class EvalResults(BaseModel):
    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="constants")

    mode: str = Field(description="'processes' (services over zenoh) or 'in-process'")
    results: list[ScenarioScore]
    wall_time: float
