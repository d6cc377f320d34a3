"""The `heuristic` backend: rule-based answers from geometry, appearance and a lexicon; no language model, and says so."""

from __future__ import annotations

from typing import Any

from asbuilt.core.errors import ConfigError, InputError
from asbuilt.core.messages.vlm import (
    InferTargetsAnswer,
    InferTargetsTask,
    LabelMasksAnswer,
    LabelMasksTask,
    MaskLabel,
    ParseInstructionAnswer,
    ParseInstructionTask,
    ParsedInstruction,
    SelectPoseAnswer,
    SelectPoseTask,
    VerifyAnswer,
    VerifyTask,
    VlmAnswer,
    VlmTask,
)

from .embeddings import Embedder
from .rules_labels import CATEGORIES, SYNONYMS, canonical, label_segment
from .rules_language import FUZZY_MIN, infer_targets, parse_instruction, select_pose
from .rules_verify import verify

MODEL = "heuristic (no language model)"


class HeuristicBackend:
    """Answers every task kind with rules; sentence embeddings (optional extra) only for fuzzy word matching."""

    def __init__(self, settings: Any = None, *, embeddings: str | None = None) -> None:
        mode = embeddings or (getattr(settings, "embeddings", "auto") if settings is not None else "auto")
        if mode == "on" and not Embedder.available():
            raise ConfigError("ASBUILT_VLM_EMBEDDINGS=on but the vlm_worker 'embeddings' extra is not installed")
        self.embedder = Embedder() if mode != "off" and Embedder.available() else None
        self.model = MODEL + (" + sentence embeddings" if self.embedder else "")

    def _resolve(self, word: str) -> str | None:
        cat = canonical(word)
        if cat is not None or self.embedder is None:
            return cat
        names = [(c, n) for c in CATEGORIES for n in SYNONYMS[c]]
        sims = self.embedder.similarity([word.strip().lower()], [n for _, n in names])[0]
        k = int(sims.argmax())
        return names[k][0] if float(sims[k]) >= FUZZY_MIN else None

    def answer(self, task: VlmTask, *, timeout_s: float | None = None) -> VlmAnswer:
        """The rule-based answer for one task."""
        if isinstance(task, LabelMasksTask):
            labels = []
            for mid in task.mask_ids:
                label, p, _ = label_segment(task.features.get(mid, {}), task.vocabulary, self._resolve)
                labels.append(MaskLabel(mask_id=mid, label=label, probability=p))
            return LabelMasksAnswer(labels=labels, model=self.model)
        if isinstance(task, VerifyTask):
            ans, p, why = verify(task.question, task.evidence)
            return VerifyAnswer(answer=ans, probability=p, rationale=why, model=self.model)
        if isinstance(task, SelectPoseTask):
            sid, why = select_pose(task.candidate_ids, task.candidate_labels, task.view_labels, self.embedder)
            return SelectPoseAnswer(selected_id=sid, rationale=why, model=self.model)
        if isinstance(task, ParseInstructionTask):
            parsed = ParsedInstruction.model_validate(parse_instruction(task.text, self.embedder))
            return ParseInstructionAnswer(parsed=parsed.model_dump(), model=self.model)
        if isinstance(task, InferTargetsTask):
            ids, why = infer_targets(task.objects, task.instruction, self.embedder)
            return InferTargetsAnswer(ids=ids, explanation=why, model=self.model)
        raise InputError(f"heuristic backend cannot answer {type(task).__name__}")

    def close(self) -> None:
        """Nothing to release."""
