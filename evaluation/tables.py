"""Text tables: the terminal summary, results.md, and the side-by-side comparison of two runs."""

from __future__ import annotations

import math

from schemas.results import EvalResults, ScenarioScore

GOAL_SCORE = 0.95


def _f(x: float | None, fmt: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def results_table(results: list[ScenarioScore]) -> str:
    """Markdown table: one row per scenario, with the report's score where the task matches."""
    head = "| suite | scenario | score | report | mean abs err (m) | max abs err (m) | MIT err (m) | end | sim s | wall s | collisions | stops |"
    rows = [head, "|" + "---|" * 12]
    for r in results:
        better = "" if r.report_score is None else (" ✓" if r.score > r.report_score else " ✗")
        rows.append(
            f"| {r.suite} | {r.scenario} | {_f(r.score)} | {_f(r.report_score)}{better} | {_f(r.mean_abs_error, '.3f')} | {_f(r.max_abs_error, '.3f')} | "
            f"{_f(r.mit_error, '.3f')} | {'reached' if r.reached_end else r.end_reason or 'not reached'} | {r.sim_time:.1f} | {r.wall_time:.1f} | {r.collisions} | {r.safety_stops} |"
        )
    return "\n".join(rows)


def goals(results: EvalResults) -> list[str]:
    """The evaluation issue's goal figures, as lines saying met / not met."""
    report = [r for r in results.results if r.suite == "report"]
    lines = []
    if report:
        # A run counts only if it also reached its end without a collision: a car that stops short
        # scores well on distance error alone.
        low = min(report, key=lambda r: r.score)
        failed = [r.scenario for r in report if not r.reached_end or r.collisions]
        ok = low.score >= GOAL_SCORE and not failed
        lines.append(f"every report task >= {GOAL_SCORE}, reached, no collision: {'met' if ok else 'NOT met'} (lowest {low.scenario} {low.score:.4f}"
                     + (f"; not reached or collided: {', '.join(failed)})" if failed else ")"))
        beaten = [r for r in report if r.report_score is not None and r.score > r.report_score and r.reached_end and not r.collisions]
        known = [r for r in report if r.report_score is not None]
        lines.append(f"above the report's own score: {len(beaten)}/{len(known)} rows")
        wall = sum(r.wall_time for r in report)
        lines.append(f"report suite wall clock: {wall:.1f} s ({results.mode}) — goal <= 60 s across processes")
    collisions = sum(r.collisions for r in results.results)
    lines.append(f"collisions in all scenarios run: {collisions} — goal 0")
    return lines


def compare_table(a: EvalResults, b: EvalResults, a_name: str = "A", b_name: str = "B") -> str:
    """Per scenario: score in A and B, the change, and whether B is better."""
    by_a = {(r.suite, r.scenario): r for r in a.results}
    by_b = {(r.suite, r.scenario): r for r in b.results}
    rows = [f"| suite | scenario | {a_name} score | {b_name} score | change | verdict | {a_name} collisions | {b_name} collisions |", "|" + "---|" * 8]
    for key in sorted(set(by_a) | set(by_b)):
        ra, rb = by_a.get(key), by_b.get(key)
        if ra is None or rb is None:
            rows.append(f"| {key[0]} | {key[1]} | {_f(ra.score if ra else None)} | {_f(rb.score if rb else None)} | - | only in one | - | - |")
            continue
        delta = rb.score - ra.score
        verdict = "better" if delta > 1e-4 or rb.collisions < ra.collisions else "worse" if delta < -1e-4 or rb.collisions > ra.collisions else "same"
        rows.append(f"| {key[0]} | {key[1]} | {ra.score:.4f} | {rb.score:.4f} | {delta:+.4f} | {verdict} | {ra.collisions} | {rb.collisions} |")
    return "\n".join(rows)
