"""Text tables: the terminal summary, results.md, and the side-by-side comparison of two runs."""

from __future__ import annotations

import math

from schemas.results import EvalResults, ScenarioScore

GOAL_SCORE = 0.95


def _f(x: float | None, fmt: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _verdict(r: ScenarioScore) -> str:
    return "-" if r.passed is None else "PASS" if r.passed else "FAIL"


def _end(r: ScenarioScore) -> str:
    if r.reached_end:
        return r.end_reason if r.endurance else "reached"  # an endurance run's end is its time limit
    text = r.end_reason or ("error" if r.error else "not reached")
    return f"{text} (stop expected)" if r.expect == "stop" else text


def _unknown(r: ScenarioScore) -> str:
    return f"{r.unknown_truth}/{r.samples}" if r.samples else "-"


def results_table(results: list[ScenarioScore]) -> str:
    """Markdown table: one row per scenario; the verdict and the score are separate columns, and
    the report's score is shown where the task matches."""
    head = ("| suite | scenario | pass | score | floor | report | mean abs err (m) | max abs err (m) | MIT err (m) | end | sim s | wall s "
            "| collisions | stops | lockstep misses | unknown truth |")
    rows = [head, "|" + "---|" * 16]
    for r in results:
        better = "" if r.report_score is None else (" ✓" if r.score > r.report_score else " ✗")
        rows.append(
            f"| {r.suite} | {r.scenario} | {_verdict(r)} | {_f(r.score)} | {_f(r.floor, '.2f')} | {_f(r.report_score)}{better} | "
            f"{_f(r.mean_abs_error, '.3f')} | {_f(r.max_abs_error, '.3f')} | {_f(r.mit_error, '.3f')} | {_end(r)} | {r.sim_time:.1f} | "
            f"{r.wall_time:.1f} | {r.collisions} | {r.safety_stops} | {r.lockstep_misses} | {_unknown(r)} |"
        )
    return "\n".join(rows)


def endurance_table(results: list[ScenarioScore]) -> str:
    """Markdown table of the runs judged on endurance limits (empty when there are none): distance
    driven, safety holds and the longest, recovery attempts, the share of time moving, collisions."""
    runs = [r for r in results if r.endurance]
    if not runs:
        return ""
    rows = ["| suite | scenario | pass | sim s | distance (m) | holds | longest hold (s) | recoveries | moving | collisions |",
            "|" + "---|" * 10]
    for r in runs:
        rows.append(f"| {r.suite} | {r.scenario} | {_verdict(r)} | {r.sim_time:.1f} | {r.distance_travelled:.1f} | {r.holds} | "
                    f"{r.longest_hold:.1f} | {r.recoveries} | {r.moving_share:.1%} | {r.collisions} |")
    return "\n".join(rows)


def with_endurance(table: str, results: list[ScenarioScore]) -> str:
    """``table``, and the endurance table under it when some runs were judged on endurance limits."""
    extra = endurance_table(results)
    return f"{table}\n\n{extra}" if extra else table


def _cell(r: ScenarioScore | None) -> str:
    if r is None:
        return "-"
    why = ""
    if r.passed is False:
        why = " collision" if r.collisions else " not reached" if not r.reached_end else ""
    return f"{_verdict(r)} {_f(r.score)}{why}"


def laws_table(results: list[ScenarioScore], laws: list[str]) -> str:
    """Markdown table for ``eval --laws``: one row per scenario, one column per law (verdict and
    score; a failure says whether it collided or never reached its end), then per law the runs
    passed, the mean score, the lowest score, runs reaching their end and collisions."""
    by = {(r.controller, r.suite, r.scenario): r for r in results}
    order = list(dict.fromkeys((r.suite, r.scenario) for r in results))
    rows = ["| suite | scenario | " + " | ".join(laws) + " |", "|" + "---|" * (2 + len(laws))]
    for suite, name in order:
        rows.append(f"| {suite} | {name} | " + " | ".join(_cell(by.get((law, suite, name))) for law in laws) + " |")

    def per_law(f) -> str:
        return " | ".join(f([r for r in results if r.controller == law]) for law in laws)

    rows.append("| **all** | passed | " + per_law(lambda rs: f"{sum(r.passed is True for r in rs)}/{len(rs)}") + " |")
    rows.append("| **all** | reached end | " + per_law(lambda rs: f"{sum(r.reached_end for r in rs)}/{len(rs)}") + " |")
    rows.append("| **all** | collisions | " + per_law(lambda rs: str(sum(r.collisions for r in rs))) + " |")
    rows.append("| **all** | mean score | " + per_law(lambda rs: _f(sum(r.score for r in rs) / len(rs)) if rs else "-") + " |")
    rows.append("| **all** | lowest score | " + per_law(lambda rs: _f(min(r.score for r in rs)) if rs else "-") + " |")
    return "\n".join(rows)


def failures_list(results: list[ScenarioScore], laws: bool = False) -> str:
    """Why each failed run failed, one line per run (empty when all passed)."""
    return "\n".join(f"FAIL {r.suite}/{r.scenario}" + (f" ({r.controller})" if laws else "") + ": " + "; ".join(r.failures)
                     for r in results if r.passed is False)


def goals(results: EvalResults) -> list[str]:
    """The evaluation issue's goal figures, as lines saying met / not met."""
    report = [r for r in results.results if r.suite == "report"]
    lines = []
    if report:
        # Only runs that pass count: a car that stops short scores well on distance error alone.
        low = min(report, key=lambda r: r.score)
        failed = [r.scenario for r in report if r.passed is not True]
        ok = low.score >= GOAL_SCORE and not failed
        lines.append(f"every report task >= {GOAL_SCORE} and passed: {'met' if ok else 'NOT met'} (lowest {low.scenario} {low.score:.4f}"
                     + (f"; failed: {', '.join(failed)})" if failed else ")"))
        beaten = [r for r in report if r.report_score is not None and r.score > r.report_score and r.passed]
        known = [r for r in report if r.report_score is not None]
        lines.append(f"above the report's own score and passed: {len(beaten)}/{len(known)} rows")
        if len(report) == len(results.results):  # only the report suite ran: the evaluation's own clock
            wall = f"{results.wall_time:.1f} s"
        else:
            wall = f"{sum(r.wall_time for r in report):.1f} s summed over its runs"
        jobs = f", {results.jobs} jobs" if results.jobs > 1 else ""
        lines.append(f"report suite wall clock: {wall} ({results.mode}{jobs}) — goal <= 20 s across processes")
    long = [r for r in results.results if r.endurance]
    if long:
        kept = [r for r in long if r.passed]
        lim = long[0].endurance
        rule = ", ".join(([f"no hold over {lim['max_hold_s']:g} s"] if "max_hold_s" in lim else [])
                         + ([f"moving >= {lim['min_moving_share']:.0%}"] if "min_moving_share" in lim else []))
        lines.append(f"endurance (0 collisions, {rule}): {'met' if len(kept) == len(long) else 'NOT met'} "
                     f"({len(kept)}/{len(long)} runs; longest hold {max(r.longest_hold for r in long):.1f} s, "
                     f"least moving {min(r.moving_share for r in long):.1%})")
    collisions = sum(r.collisions for r in results.results)
    lines.append(f"collisions in all scenarios run: {collisions} — goal 0")
    misses = sum(r.lockstep_misses for r in results.results)
    unknown = sum(r.unknown_truth for r in results.results)
    samples = sum(r.samples for r in results.results)
    timeout = f" (answer wait {results.lockstep_timeout:g} s)" if results.lockstep_timeout is not None else ""
    lines.append(f"lockstep misses: {misses}{timeout}; samples with unknown truth: {unknown}/{samples} (left out of the scores)")
    return lines


ENDURANCE_MOVING_STEP = 0.005
"""A change in an endurance run's share of time moving smaller than this (half a point) is no change."""


def compare_table(a: EvalResults, b: EvalResults, a_name: str = "A", b_name: str = "B") -> str:
    """Per scenario: pass/fail and score in A and B, the change, and whether B is better. A run
    that starts failing is worse, one that starts passing better, whatever the scores do. Else
    collisions decide, then, for an endurance run (judged on holds and time moving, not on the
    distance score), the share of time moving (by more than ENDURANCE_MOVING_STEP), else the score."""
    by_a = {(r.suite, r.scenario): r for r in a.results}
    by_b = {(r.suite, r.scenario): r for r in b.results}
    rows = [f"| suite | scenario | {a_name} pass | {b_name} pass | {a_name} score | {b_name} score | change | verdict "
            f"| {a_name} collisions | {b_name} collisions |", "|" + "---|" * 10]
    for key in sorted(set(by_a) | set(by_b)):
        ra, rb = by_a.get(key), by_b.get(key)
        if ra is None or rb is None:
            rows.append(f"| {key[0]} | {key[1]} | {_verdict(ra) if ra else '-'} | {_verdict(rb) if rb else '-'} | "
                        f"{_f(ra.score if ra else None)} | {_f(rb.score if rb else None)} | - | only in one | - | - |")
            continue
        delta = rb.score - ra.score
        judged = ra.passed is not None and rb.passed is not None
        if judged and ra.passed != rb.passed:
            verdict = "better" if rb.passed else "worse"
        elif rb.collisions != ra.collisions:
            verdict = "better" if rb.collisions < ra.collisions else "worse"
        elif ra.endurance and rb.endurance:
            moved = rb.moving_share - ra.moving_share
            verdict = "better" if moved > ENDURANCE_MOVING_STEP else "worse" if moved < -ENDURANCE_MOVING_STEP else "same"
        else:
            verdict = "better" if delta > 1e-4 else "worse" if delta < -1e-4 else "same"
        rows.append(f"| {key[0]} | {key[1]} | {_verdict(ra)} | {_verdict(rb)} | {ra.score:.4f} | {rb.score:.4f} | {delta:+.4f} | {verdict} "
                    f"| {ra.collisions} | {rb.collisions} |")
    return "\n".join(rows)
