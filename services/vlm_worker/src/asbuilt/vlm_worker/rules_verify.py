"""Rule-based answers to verification questions from the geometric evidence a task carries.

Evidence keys consumed (see VerifyTask): `check`; continuity: `gap_m`, `angle_deg`, `radius_ratio`;
boundary: `end_in_frame`, `border_distance_px`; structural: `on_wall_plane`, `wall_distance_m`;
any check: `distance_m` with `threshold_m`. The check is taken from `check`, else from the question's words.
"""

from __future__ import annotations

from typing import Any

from .rules_labels import low, ramp

NO_EVIDENCE_P = 0.5


def check_kind(question: str, evidence: dict[str, Any]) -> str:
    """'continuity' | 'boundary' | 'structural' | 'generic' for this question."""
    kind = str(evidence.get("check", "")).strip().lower()
    if kind in ("continuity", "boundary", "structural"):
        return kind
    q = question.lower()
    if any(w in q for w in ("outside the", "out of the", "leave the", "leaves the", "extend beyond", "extend outside", "frame", "field of view")):
        return "boundary"
    if any(w in q for w in ("wall", "ceiling surface", "floor surface", "terminate into", "terminates into", "embedded")):
        return "structural"
    if any(w in q for w in ("connect", "joint", "continue", "continues", "same pipe")):
        return "continuity"
    return "generic"


def _num(evidence: dict[str, Any], key: str) -> float | None:
    v = evidence.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def verify(question: str, evidence: dict[str, Any]) -> tuple[bool, float, str]:
    """(answer, probability of that answer, rationale) from the evidence; 0.5 when there is none."""
    kind = check_kind(question, evidence)
    p_yes: float | None = None
    why: list[str] = []
    if kind == "continuity":
        gap = _num(evidence, "gap_m")
        if gap is not None:
            p_yes = low(gap, 0.03, 0.15)
            why.append(f"gap {gap:.3f} m")
            angle = _num(evidence, "angle_deg")
            if angle is not None:
                p_yes *= low(angle, 10.0, 30.0)
                why.append(f"axis angle {angle:.1f} deg")
            ratio = _num(evidence, "radius_ratio")
            if ratio is not None:
                p_yes *= ramp(ratio, 0.5, 0.8)
                why.append(f"radius ratio {ratio:.2f}")
    elif kind == "boundary":
        if isinstance(evidence.get("end_in_frame"), bool):
            p_yes = 0.05 if evidence["end_in_frame"] else 0.95
            why.append("end point " + ("inside" if evidence["end_in_frame"] else "outside") + " the frame")
        bd = _num(evidence, "border_distance_px")
        if bd is not None:
            if p_yes is None:
                p_yes = low(bd, 2.0, 10.0)
            why.append(f"{bd:.0f} px from the image border")
    elif kind == "structural":
        if isinstance(evidence.get("on_wall_plane"), bool):
            p_yes = 0.95 if evidence["on_wall_plane"] else 0.05
            why.append("end point " + ("on" if evidence["on_wall_plane"] else "off") + " a wall plane")
        wd = _num(evidence, "wall_distance_m")
        if wd is not None:
            q = low(wd, 0.05, 0.15)
            p_yes = q if p_yes is None else (p_yes + q) / 2.0
            why.append(f"{wd:.3f} m from the nearest wall plane")
    if p_yes is None:
        d, thr = _num(evidence, "distance_m"), _num(evidence, "threshold_m")
        if d is not None and thr is not None and thr > 0:
            p_yes = low(d, thr, 2.0 * thr)
            why.append(f"distance {d:.3f} m against threshold {thr:.3f} m")
    if p_yes is None:
        return False, NO_EVIDENCE_P, f"{kind} check: no geometric evidence to decide; undecided"
    answer = p_yes >= 0.5
    prob = p_yes if answer else 1.0 - p_yes
    return answer, round(min(0.97, max(0.5, prob)), 3), f"{kind} check: " + ", ".join(why) + (" -> yes" if answer else " -> no")
