"""The reasoner's logic behind the bus: one ReasonRequest in, one ReasonResult out (no zenoh here)."""

from __future__ import annotations

import time

from asbuilt.core.logging import get_logger
from asbuilt.core.messages.graph import SceneGraph
from asbuilt.core.messages.reasoner import CheckStep, ReasonRequest, ReasonResult

from .graph import build_edges, build_elements, node_of
from .plausibility import Chain, run_chain
from .settings import ReasonerSettings

log = get_logger(__name__)


class Reasoner:
    """Fits primitives, builds the scene graph and runs the plausibility chain with fixed settings."""

    def __init__(self, settings: ReasonerSettings | None = None) -> None:
        self.settings = settings or ReasonerSettings()

    def reason(self, req: ReasonRequest) -> ReasonResult:
        """One reasoning round over the request's instances (see asbuilt.core.messages.reasoner)."""
        t0 = time.perf_counter()
        steps: list[CheckStep] = []
        elements = build_elements(req.instances, self.settings, steps)
        edges = build_edges(elements, req.site, self.settings)
        chain = Chain(s=self.settings, cameras=list(req.cameras), site=req.site, verified=dict(req.verified),
                      elements=elements, edges=edges, steps=steps)
        run_chain(chain)
        open_ends = [e for e in chain.ends if e.status in ("pending", "unexplained")]
        consistent = not open_ends
        confident = not chain.ambiguous
        chain.step("summary", "scene", "info",
                   f"{len(elements)} instances, {len(edges)} edges, {len(chain.ends)} pipe ends "
                   f"({len(open_ends)} open), {len(chain.ambiguous)} ambiguous, {len(chain.questions)} questions, "
                   f"{len(chain.operations)} operations",
                   consistent=consistent, confident=confident)
        elapsed = (time.perf_counter() - t0) * 1000
        log.info("reasoned", extra={"fields": {"job_id": req.job_id, "instances": len(elements), "edges": len(edges),
                                               "open_ends": len(open_ends), "elapsed_ms": round(elapsed, 1)}})
        return ReasonResult(
            graph=SceneGraph(nodes=[node_of(e) for e in elements], edges=edges),
            ends=chain.ends,
            ambiguous=chain.ambiguous,
            questions=chain.questions,
            hypotheses=chain.hypotheses,
            operations=sorted(chain.operations, key=lambda o: (o.priority, o.id)),
            steps=chain.steps,
            consistent=consistent,
            confident=confident,
            elapsed_ms=elapsed,
        )
