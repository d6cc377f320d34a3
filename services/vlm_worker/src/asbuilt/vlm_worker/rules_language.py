"""Lexicon rules for the language tasks: instruction parsing (seed 001 Fig. 3.2 JSON), target inference, pose choice.

No language model: verbs map to robot actions, nouns to objects and parts, phrases to spatial relations;
an optional `Embedder` maps words outside the lexicon to their nearest lexicon entry.
"""

from __future__ import annotations

import re
from typing import Any, Protocol

import numpy as np


class Similarity(Protocol):
    """What the rules need from an embedder: (len(a), len(b)) cosine similarities."""

    def similarity(self, a: list[str], b: list[str]) -> np.ndarray: ...


FUZZY_MIN = 0.6
"""Least embedding similarity for a fuzzy match to count."""

ROOMS = (
    "living room", "dining room", "store room", "laundry room", "plant room", "boiler room", "server room",
    "meeting room", "bedroom", "kitchen", "bathroom", "balcony", "corridor", "hallway", "study", "studio",
    "garden", "office", "basement", "garage", "toilet room", "restroom", "lobby", "staircase",
)
PARTS = (
    "handwheel", "hand wheel", "flush button", "light switch", "power button", "handle", "knob", "button",
    "switch", "dial", "lever", "wheel", "pedal", "plug", "cord", "latch", "key", "tap", "faucet", "remote",
)
OBJECTS = (
    "french door", "sliding door", "fire door", "door", "drawer", "cabinet", "cupboard", "wardrobe", "window",
    "radiator", "thermostat", "valve", "pipe", "pump", "boiler", "heater", "light", "lamp", "tv", "television",
    "fridge", "refrigerator", "oven", "microwave", "stove", "dishwasher", "washing machine", "sink", "basin",
    "toilet", "urinal", "shower", "bathtub", "desk", "table", "chair", "couch", "sofa", "bed", "shelf",
    "bookshelf", "fan", "socket", "outlet", "sprinkler", "vent", "partition", "wall", "ceiling", "floor",
    "panel", "fire extinguisher", "kettle", "computer", "monitor", "printer", "bin", "box",
)
ADJECTIVES = (
    "red", "green", "blue", "yellow", "white", "black", "grey", "gray", "brown", "orange", "purple", "pink",
    "silver", "golden", "wooden", "metal", "metallic", "steel", "copper", "plastic", "glass", "leather",
    "concrete", "brass", "round", "square", "rectangular", "small", "large", "big", "tall", "short", "long",
    "upper", "lower", "top", "bottom", "left", "right", "front", "back", "rough", "smooth", "shiny", "matte",
)
COLORS = ("red", "green", "blue", "yellow", "white", "black", "grey", "gray", "brown", "orange", "purple", "pink", "silver", "golden")
RELATIONS = (
    ("to the left of", "left of"), ("on the left of", "left of"), ("left of", "left of"),
    ("to the right of", "right of"), ("on the right of", "right of"), ("right of", "right of"),
    ("in front of", "in front of"), ("on top of", "on top of"), ("next to", "next to"), ("close to", "near"),
    ("beside", "next to"), ("behind", "behind"), ("above", "above"), ("below", "below"), ("under", "under"),
    ("underneath", "under"), ("beneath", "under"), ("between", "between"), ("near", "near"), ("by", "next to"),
    ("on", "on"), ("inside", "inside"), ("in", "inside"), ("at", "at"),
)
PHRASAL = {"turn on": "switch_on", "switch on": "switch_on", "turn off": "switch_off", "switch off": "switch_off", "plug in": "plug_in", "pick up": "pick"}
VERBS = {
    "open": "open", "close": "close", "shut": "close", "turn": "turn", "rotate": "turn", "twist": "turn",
    "adjust": "turn", "control": "turn", "set": "turn", "regulate": "turn", "press": "press", "push": "push",
    "pull": "pull", "flush": "flush", "unplug": "unplug", "plug": "plug_in", "step": "step", "activate": "switch_on",
    "start": "switch_on", "stop": "switch_off", "isolate": "close", "lock": "turn", "unlock": "turn", "ring": "press",
}
DEFAULT_PART = {
    "door": "handle", "french door": "handle", "sliding door": "handle", "fire door": "handle", "drawer": "handle",
    "cabinet": "handle", "cupboard": "handle", "wardrobe": "handle", "window": "handle", "fridge": "handle",
    "refrigerator": "handle", "oven": "handle", "dishwasher": "handle", "microwave": "button", "radiator": "dial",
    "thermostat": "dial", "valve": "handwheel", "light": "light switch", "lamp": "switch", "tv": "power button",
    "television": "power button", "toilet": "flush button", "sink": "tap", "basin": "tap", "shower": "tap",
    "bathtub": "tap", "fan": "switch", "heater": "dial", "stove": "knob", "pump": "switch", "washing machine": "dial",
    "bin": "pedal", "kettle": "switch", "computer": "power button", "monitor": "power button", "printer": "button",
}
PART_ACTION = {
    "handle": {"open": "hook_pull", "close": "hook_pull", "pull": "hook_pull", "turn": "hook_turn", "push": "tip_push"},
    "knob": {"open": "pinch_pull", "pull": "pinch_pull", "turn": "rotate", "close": "tip_push", "switch_on": "rotate", "switch_off": "rotate"},
    "dial": {"*": "rotate"}, "handwheel": {"*": "rotate"}, "hand wheel": {"*": "rotate"}, "wheel": {"*": "rotate"},
    "tap": {"*": "rotate"}, "faucet": {"*": "rotate"}, "lever": {"*": "hook_turn"},
    "button": {"*": "key_press"}, "power button": {"*": "key_press"}, "flush button": {"*": "key_press"},
    "switch": {"*": "tip_push"}, "light switch": {"*": "tip_push"}, "remote": {"*": "key_press"}, "key": {"*": "key_press"},
    "pedal": {"*": "foot_push"}, "plug": {"plug_in": "plug_in", "unplug": "unplug", "*": "plug_in"},
    "cord": {"*": "unplug"}, "latch": {"*": "tip_push"},
}
FUNCTIONS = {
    ("hygiene", "wash", "washing", "clean", "hands", "toilet", "restroom", "pee", "urinate"): ("sink", "basin", "toilet", "urinal", "shower", "bathtub", "tap"),
    ("hungry", "eat", "food", "snack", "cook", "cooking", "meal"): ("fridge", "refrigerator", "oven", "microwave", "stove", "food"),
    ("drink", "thirsty", "water"): ("tap", "sink", "basin", "fridge", "kettle", "pipe"),
    ("sit", "seat", "rest", "tired"): ("chair", "sofa", "couch", "bench", "stool"),
    ("sleep", "nap"): ("bed", "sofa", "couch"),
    ("dark", "light", "lighting", "see", "illuminate", "bright"): ("light", "lamp", "window"),
    ("air", "ventilation", "ventilate", "stuffy", "fresh"): ("vent", "window", "fan"),
    ("fire", "extinguish", "flame"): ("sprinkler", "fire extinguisher", "fire door"),
    ("enter", "exit", "leave", "escape", "walk through"): ("door", "french door", "fire door", "sliding door"),
    ("store", "storage", "put away", "keep"): ("cabinet", "drawer", "shelf", "wardrobe", "cupboard", "box"),
    ("work", "write", "study"): ("desk", "table", "computer"),
    ("watch", "movie", "film"): ("tv", "television", "monitor"),
    ("warm", "cold", "heat", "heating", "temperature"): ("radiator", "heater", "thermostat", "boiler"),
    ("flow", "supply", "leak", "shut off", "isolate", "plumbing"): ("valve", "pipe", "pump", "tap"),
    ("rubbish", "trash", "garbage", "waste"): ("bin",),
}
SUPERLATIVES = {
    ("smallest", "smaller", "small one", "child", "kid", "little", "tiny"): ("size", min),
    ("largest", "larger", "biggest", "bigger", "large one", "big one"): ("size", max),
    ("highest", "higher", "top", "upper", "uppermost"): ("z", max),
    ("lowest", "lower", "bottom"): ("z", min),
    ("leftmost", "left-most", "left one"): ("x", min),
    ("rightmost", "right-most", "right one"): ("x", max),
}
_STOP = {"the", "a", "an", "of", "to", "and", "with", "using", "use", "by", "for", "my", "this", "that", "it", "please", "then", "so", "i", "me", "do", "how", "can", "you"}


def _norm(text: str) -> str:
    return " ".join(re.sub(r"[^a-z0-9\- ]+", " ", text.lower()).split())


def _find_phrases(text: str, phrases: tuple[str, ...]) -> list[tuple[int, str]]:
    """(word index, phrase) of every non-overlapping lexicon phrase in `text`, longest phrases first."""
    words = text.split()
    taken = [False] * len(words)
    found: list[tuple[int, str]] = []
    for phrase in sorted(phrases, key=lambda p: -len(p.split())):
        pw = phrase.split()
        n = len(pw)
        for i in range(len(words) - n + 1):
            if any(taken[i : i + n]):
                continue
            plural = n == 1 and words[i] in (phrase + "s", phrase + "es")
            if words[i : i + n] == pw or plural:
                found.append((i, phrase))
                for k in range(i, i + n):
                    taken[k] = True
    return sorted(found)


def _adjectives_before(words: list[str], i: int) -> list[str]:
    out: list[str] = []
    j = i - 1
    while j >= 0 and words[j] in ADJECTIVES:
        out.insert(0, words[j])
        j -= 1
    return out


class _Nouns:
    """Noun phrases of one text span: [(index, noun, phrase with adjectives, is_part)]."""

    def __init__(self, text: str, fuzzy: Similarity | None) -> None:
        self.words = text.split()
        hits = _find_phrases(text, PARTS + OBJECTS)
        known = {i for i, p in hits for i in range(i, i + len(p.split()))}
        if fuzzy is not None:
            for i, w in enumerate(self.words):
                if i in known or w in _STOP or w in ADJECTIVES or w in VERBS or len(w) < 3:
                    continue
                lex = list(PARTS + OBJECTS)
                sims = fuzzy.similarity([w], lex)[0]
                k = int(np.argmax(sims))
                if float(sims[k]) >= FUZZY_MIN:
                    hits.append((i, lex[k]))
            hits.sort()
        self.items = [(i, noun, " ".join([*_adjectives_before(self.words, i), noun]), noun in PARTS) for i, noun in hits]

    def objects(self) -> list[tuple[str, str]]:
        return [(n, p) for _, n, p, part in self.items if not part]

    def parts(self) -> list[tuple[str, str]]:
        return [(n, p) for _, n, p, part in self.items if part]


def parse_instruction(text: str, fuzzy: Similarity | None = None) -> dict[str, Any]:
    """The seed-001 Fig. 3.2 JSON (plus `action`) for a task description."""
    raw = text.strip()
    t = _norm(raw)
    space = ""
    for room in sorted(ROOMS, key=len, reverse=True):
        m = re.search(rf"\b(?:in|inside|of|at) (?:the |my |our )?{room}s?\b", t)
        if m:
            space = room
            t = (t[: m.start()] + t[m.end() :]).strip()
            break
    verb = ""
    for phrase, cls in PHRASAL.items():
        if re.search(rf"\b{phrase}\b", t):
            verb = cls
            t = re.sub(rf"\b{phrase}\b", " ", t, count=1)
            break
    t = " ".join(t.split())
    if not verb:
        for w in t.split():
            if w in VERBS:
                verb = VERBS[w]
                break
    head, relation, tail = t, "", ""
    for phrase, rel in RELATIONS:
        m = re.search(rf"\b{phrase}\b", t)
        if not m:
            continue
        before, after = t[: m.start()].strip(), t[m.end() :].strip()
        if _Nouns(before, None).items and _Nouns(after, fuzzy).items:
            head, relation, tail = before, rel, after
            break
    head_nouns = _Nouns(head, fuzzy)
    tail_nouns = _Nouns(tail, fuzzy) if tail else None
    objs, parts = head_nouns.objects(), head_nouns.parts()
    obj_noun, obj_phrase = objs[-1] if objs else ("", "")
    if parts:
        part = parts[-1][0]
        part_phrase = parts[-1][1]
        if not obj_noun and tail_nouns and relation in ("on", "at", "inside"):
            obj_noun, obj_phrase = (tail_nouns.objects() or [("", "")])[-1]
    else:
        part = DEFAULT_PART.get(obj_noun, obj_noun)
        part_phrase = part
    hierarchy = [p for p in (obj_phrase, part_phrase) if p]
    if len(hierarchy) == 2 and hierarchy[0] == hierarchy[1]:
        hierarchy = hierarchy[:1]
    referents = [p for _, p in tail_nouns.objects()] if tail_nouns else []
    if tail_nouns and not referents:
        referents = [p for _, p in tail_nouns.parts()]
    if relation in ("on", "at", "inside") and referents and obj_phrase in referents:
        referents = [r for r in referents if r != obj_phrase]
    spatial = []
    if relation and referents:
        subject = obj_phrase or part_phrase
        spatial = [f"{subject} is {relation} the {referents[0]}"] + [f"{referents[k]} is {relation} the {referents[k + 1]}" for k in range(len(referents) - 1) if relation == "between"]
    rules = PART_ACTION.get(part, {})
    action = rules.get(verb) or rules.get("*") or ""
    steps: list[str] = []
    if referents:
        steps.append(f"locate the {referents[0]}")
        if obj_phrase:
            steps.append(f"find the {obj_phrase} {relation} the {referents[0]}")
    elif obj_phrase:
        steps.append(f"locate the {obj_phrase}")
    if part_phrase and part_phrase != obj_phrase:
        steps.append(f"locate the {part_phrase}" + (f" of the {obj_phrase}" if obj_phrase else ""))
    if action:
        steps.append(f"{action.replace('_', ' ')} the {part_phrase or obj_phrase}")
    return {
        "prompt": raw,
        "space": space,
        "task_solving_sequence": steps,
        "location_context": "true" if spatial else "false",
        "spatial_relation": spatial,
        "referent_object_hierarchy": referents,
        "acted_on_object": part_phrase or obj_phrase,
        "acted_on_object_hierarchy": hierarchy,
        "action": action,
    }


def _object_class(obj: dict[str, Any]) -> str:
    for key in ("class", "label", "category", "name"):
        if isinstance(obj.get(key), str):
            return _norm(obj[key])
    return ""


def _size(obj: dict[str, Any]) -> float | None:
    s = obj.get("size")
    if isinstance(s, (int, float)) and not isinstance(s, bool):
        return float(s)
    if isinstance(s, (list, tuple)) and s and all(isinstance(v, (int, float)) for v in s):
        return float(np.prod([abs(float(v)) for v in s]))
    return None


def _coord(obj: dict[str, Any], axis: int) -> float | None:
    p = obj.get("position")
    if isinstance(p, (list, tuple)) and len(p) > axis and isinstance(p[axis], (int, float)):
        return float(p[axis])
    return None


def infer_targets(objects: list[dict[str, Any]], instruction: str, fuzzy: Similarity | None = None) -> tuple[list[int], str]:
    """(ids, explanation): objects whose class the instruction names or implies, filtered by colour and superlatives."""
    t = _norm(instruction)
    words = set(t.split())
    named = {n for _, n in _find_phrases(t, OBJECTS + PARTS)}
    implied: set[str] = set()
    reasons: list[str] = []
    for keys, classes in FUNCTIONS.items():
        hit = [k for k in keys if re.search(rf"\b{re.escape(k)}\b", t)]
        if hit:
            implied.update(classes)
            reasons.append(f"'{hit[0]}' suggests {', '.join(classes)}")
    scored: list[tuple[int, float, dict[str, Any]]] = []
    classes = [_object_class(o) for o in objects]
    sims = None
    if fuzzy is not None and classes:
        wanted = sorted(named | implied) or [t]
        sims = fuzzy.similarity([c or "object" for c in classes], wanted).max(axis=1)
    for k, obj in enumerate(objects):
        cls = classes[k]
        head = cls.split()[-1] if cls else ""
        score = 0.0
        if cls and (cls in named or head in named or re.search(rf"\b{re.escape(cls)}s?\b", t)):
            score = 1.0
        elif cls and (cls in implied or head in implied):
            score = 0.8
        elif sims is not None and float(sims[k]) >= FUZZY_MIN:
            score = float(sims[k])
        if score <= 0:
            continue
        color = _norm(str(obj.get("color", "")))
        wanted = [c for c in COLORS if c in words]
        if wanted and color:
            if any(c in color.split() for c in wanted):
                score += 0.1
            else:
                continue
        scored.append((int(obj["id"]), score, obj))
    if not scored:
        return [], "no object in the list matches the instruction" + (f" ({'; '.join(reasons)})" if reasons else "")
    best = max(s for _, s, _ in scored)
    keep = [(i, s, o) for i, s, o in scored if s >= best - 0.15]
    for keys, (attr, pick) in SUPERLATIVES.items():
        if any(re.search(rf"\b{re.escape(k)}\b", t) for k in keys):
            vals = [(i, _size(o) if attr == "size" else _coord(o, {"x": 0, "y": 1, "z": 2}[attr])) for i, _, o in keep]
            vals = [(i, v) for i, v in vals if v is not None]
            if vals:
                chosen = pick(vals, key=lambda iv: iv[1])[0]
                names = ", ".join(f"{i}" for i, _, _ in keep)
                return [chosen], f"candidates {names} fit the instruction; {pick.__name__} {attr} picks {chosen}" + (f" ({'; '.join(reasons)})" if reasons else "")
    ids = [i for i, _, _ in keep]
    return ids, f"objects {', '.join(map(str, ids))} match by class" + (f" ({'; '.join(reasons)})" if reasons else "")


def _label_match(a: str, b: str, fuzzy: Similarity | None) -> float:
    a, b = _norm(a), _norm(b)
    if not a or not b:
        return 0.0
    if a == b or a.rstrip("s") == b.rstrip("s"):
        return 1.0
    if a.split()[-1] == b.split()[-1]:
        return 0.8
    if fuzzy is not None:
        s = float(fuzzy.similarity([a], [b])[0, 0])
        return s if s >= FUZZY_MIN else 0.0
    return 0.0


def select_pose(candidate_ids: list[int], candidate_labels: dict[int, list[str]], view_labels: list[str], fuzzy: Similarity | None = None) -> tuple[int, str]:
    """(id, rationale): the candidate whose visible semantics best match the view's (F1 of matched labels)."""
    if not view_labels or not any(candidate_labels.get(c) for c in candidate_ids):
        return candidate_ids[0], "no semantic labels to compare; the first candidate (depth-matching rank) is kept"
    best_id, best_score, best_why = candidate_ids[0], -1.0, ""
    for cid in candidate_ids:
        labels = candidate_labels.get(cid, [])
        if not labels:
            score, why = 0.0, "no labels"
        else:
            matches = [max(_label_match(v, c, fuzzy) for c in labels) for v in view_labels]
            back = [max(_label_match(c, v, fuzzy) for v in view_labels) for c in labels]
            recall, precision = float(np.mean(matches)), float(np.mean(back))
            score = 0.0 if recall + precision == 0 else 2 * recall * precision / (recall + precision)
            why = f"view {view_labels} vs candidate {labels}: match {score:.2f}"
        if score > best_score:
            best_id, best_score, best_why = cid, score, why
    return best_id, f"candidate {best_id}: {best_why}"
