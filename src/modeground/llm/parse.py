"""Turns an LLM's reply (``<plan>``, ``<feasibility>``, ``<selected_features>``,
``<goal>``) into a :class:`TaskSpec`.

Replies are read, never run: each section's literal is cut out with Python's tokenizer
(which drops ``# comments`` and maps JSON's ``true/false/null``) and read with
``ast.literal_eval``. What real models get wrong in harmless ways (prose around the tags,
code fences, JSON or Python syntax, quotes, trailing commas, ids as strings, missing
pairs) is accepted and reported in ``ParsedPlan.notes``; what makes the plan ambiguous
raises :class:`ReplyError` quoting the offending part.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from dataclasses import dataclass

import numpy as np

from modeground.errors import InputError
from modeground.spec import Mode, TaskSpec, shortest_paths

SECTIONS = ("plan", "feasibility", "selected_features", "goal")
_OPEN, _CLOSE = "([{", ")]}"
_JSON_NAMES = {"true": "True", "false": "False", "null": "None", "none": "None"}
_TRUE_WORDS = {"true", "yes", "feasible", "1"}
_FALSE_WORDS = {"false", "no", "infeasible", "0"}


class _DictItems(list):
    """A dict literal's ``(key, value)`` entries in order, duplicates kept."""


class ReplyError(InputError):
    """A reply that cannot become a plan; the message quotes the offending part."""


@dataclass(frozen=True)
class ParsedPlan:
    spec: TaskSpec
    notes: tuple[str, ...]


def parse_reply(text: str, available_features: list[str] | tuple[str, ...], task: str = "") -> ParsedPlan:
    """``text``: the model's reply; ``available_features``: the names offered to it."""
    notes: list[str] = []
    steps = _parse_plan(_literal(text, "plan"))
    ids = [i for i, _ in steps]
    transitions, allow_reversal = _parse_feasibility(_literal(text, "feasibility", as_pairs=True), steps, notes)
    features = _parse_features(text, available_features, notes)
    goals = _parse_goals(text, ids, available_features, features, notes)
    _check_reachable(steps, transitions)
    descriptions = [d for _, d in steps]
    modes = tuple(Mode(name, desc) for name, desc in zip(_mode_names(descriptions), descriptions))
    index = {step_id: k for k, step_id in enumerate(ids)}
    spec = TaskSpec(modes=modes, transitions=tuple((index[i], index[j]) for i, j in transitions),
                    allow_reversal=allow_reversal, task=task, features=tuple(features), goals=tuple(goals))
    return ParsedPlan(spec, tuple(notes))


# --- sections and literals --------------------------------------------------------------

def _section(text: str, tag: str) -> str | None:
    """The last non-empty ``<tag>...</tag>``. Without any, an unclosed ``<tag>`` (a reply cut
    short) up to the next tag, if it holds a bracket: prose that merely names a tag does not."""
    opening = rf"<\s*{tag}\s*>"
    closed = _bodies(rf"{opening}((?:(?!{opening}).)*?)<\s*/\s*{tag}\s*>", text)
    if closed:
        return closed[-1]
    any_tag = rf"<\s*/?\s*(?:{'|'.join(SECTIONS)})\s*>"
    unclosed = [b for b in _bodies(rf"<\s*{tag}\s*>(.*?)(?={any_tag}|\Z)", text) if any(c in b for c in _OPEN)]
    return unclosed[-1] if unclosed else None


def _bodies(pattern: str, text: str) -> list[str]:
    bodies = [re.sub(r"^\s*```\w*\s*$", "", m, flags=re.M).strip()
              for m in re.findall(pattern, text, flags=re.S | re.I)]
    return [b for b in bodies if b]


def _quote(text: str, limit: int = 120) -> str:
    flat = " ".join(text.split())
    return repr(flat if len(flat) <= limit else flat[: limit - 3] + "...")


def _literal_sources(body: str):
    """Python source of each top-level bracketed expression in ``body`` in turn (prose
    before the literal may hold brackets too), comments dropped; stops at one left open."""
    start = 0
    while (start := _next_open(body, start)) >= 0:
        out: list[tuple[int, str]] = []
        depth, end = 0, None
        try:
            for tok in tokenize.generate_tokens(io.StringIO(body[start:]).readline):
                if tok.type in (tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT):
                    continue
                name = tok.type == tokenize.NAME
                out.append((tok.type, _JSON_NAMES.get(tok.string.lower(), tok.string) if name else tok.string))
                depth += tok.type == tokenize.OP and tok.string in _OPEN
                depth -= tok.type == tokenize.OP and tok.string in _CLOSE
                if depth == 0:
                    end = start + _offset(body[start:], tok.end)
                    break
        except (tokenize.TokenError, IndentationError, SyntaxError):
            return
        if end is None:
            return
        yield tokenize.untokenize(out)
        start = end


def _next_open(text: str, start: int) -> int:
    return min((i for i in (text.find(c, start) for c in _OPEN) if i >= 0), default=-1)


def _offset(text: str, position: tuple[int, int]) -> int:
    row, col = position
    return sum(len(line) for line in text.splitlines(keepends=True)[: row - 1]) + col


def _literal(text: str, tag: str, required: bool = True, as_pairs: bool = False):
    """The section's literal; ``as_pairs`` returns a top-level dict as its ``(key, value)``
    list, so that a key given twice is seen rather than silently overwritten."""
    body = _section(text, tag)
    if body is None:
        if required:
            raise ReplyError(f"the reply has no <{tag}> section")
        return None
    for source in _literal_sources(body):
        try:
            node = _unwrapped(ast.parse(source, mode="eval").body)
            if as_pairs and isinstance(node, ast.Dict):
                return _DictItems((ast.literal_eval(k), ast.literal_eval(v)) for k, v in zip(node.keys, node.values))
            return ast.literal_eval(node)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            continue
    raise ReplyError(f"the <{tag}> section is not a Python or JSON literal: {_quote(body)}")


def _unwrapped(node: ast.expr) -> ast.expr:
    """``{"steps": [...]}``, as JSON-minded models write it, becomes ``[...]``."""
    if isinstance(node, ast.Dict) and len(node.keys) == 1 and isinstance(node.values[0], (ast.Dict, ast.List)):
        key = node.keys[0]
        if isinstance(key, ast.Constant) and isinstance(key.value, str) and not _looks_like_id(key.value):
            return node.values[0]
    return node


def _looks_like_id(value) -> bool:
    return isinstance(value, int) or (isinstance(value, str) and value.strip().isdigit())


def _step_id(value, where: str, known: list[int] | None = None) -> int:
    if isinstance(value, bool) or not _looks_like_id(value):
        raise ReplyError(f"{where} names the step {value!r}; step ids are integers")
    step = int(value.strip()) if isinstance(value, str) else value
    if known is not None and step not in known:
        raise ReplyError(f"{where} names step {step}, which is not in the plan (steps {_id_range(known)})")
    return step


def _id_range(ids: list[int]) -> str:
    return f"{ids[0]}..{ids[-1]}" if ids else "none"


# --- plan -------------------------------------------------------------------------------

_DESC_KEYS = ("desc", "description", "name", "step", "action", "text")


def _parse_plan(value) -> list[tuple[int, str]]:
    """``[(id, description), ...]`` in id order, ids checked to be 0.. or 1.. contiguous."""
    if isinstance(value, dict):
        items = [{"id": k, "desc": v} for k, v in value.items()]
    elif isinstance(value, (list, tuple)):
        items = [{"id": n + 1, "desc": v} if isinstance(v, str) else v for n, v in enumerate(value)]
    else:
        raise ReplyError(f"the <plan> section must be a list of steps, got {_quote(repr(value))}")
    if not items:
        raise ReplyError("the <plan> section lists no steps")
    steps = []
    for item in items:
        if not isinstance(item, dict) or "id" not in item:
            raise ReplyError(f"the <plan> section has the step {_quote(repr(item))}; expected {{'id': ..., 'desc': ...}}")
        desc = next((item[k] for k in _DESC_KEYS if isinstance(item.get(k), str)), None)
        if desc is None:
            raise ReplyError(f"the <plan> step {_quote(repr(item))} has no 'desc'")
        steps.append((_step_id(item["id"], "the <plan> section"), desc.strip()))
    ids = [i for i, _ in steps]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        raise ReplyError(f"the <plan> section uses the step id {duplicates[0]} more than once: {_quote(repr(value))}")
    ordered = sorted(ids)
    if ordered != list(range(ordered[0], ordered[0] + len(ids))) or ordered[0] not in (0, 1):
        raise ReplyError(f"the <plan> step ids {ids} are not contiguous from 1; expected 1..{len(ids)}")
    return sorted(steps)


_STOP_WORDS = {"a", "an", "the", "with", "to", "of", "in", "into", "and", "at", "from", "on", "onto", "its", "it"}


def _mode_names(descriptions: list[str]) -> list[str]:
    """Short unique identifiers: ``'Reach the can in tray 1'`` -> ``'reach_can_tray_1'``."""
    names: list[str] = []
    for desc in descriptions:
        words = [w for w in re.findall(r"[a-z0-9]+", desc.lower()) if w not in _STOP_WORDS][:4] or ["step"]
        name = "_".join(words)
        names.append(name if name not in names else f"{name}_{len(names) + 1}")
    return names


# --- feasibility ------------------------------------------------------------------------

def _feasibility_entries(value) -> list[tuple[object, object, object]]:
    """``(i, j, feasible)`` from a dict of pairs, a nested dict, or a list of triples or records."""
    if isinstance(value, dict):
        value = _DictItems(value.items())
    if isinstance(value, _DictItems):
        entries = []
        for key, flag in value:
            if isinstance(flag, dict):  # {1: {2: True, 3: False}}
                entries += [(key, j, f) for j, f in flag.items()]
            elif isinstance(key, tuple) and len(key) == 2:
                entries.append((*key, flag))
            elif isinstance(key, str) and len(parts := re.findall(r"-?\w+", key)) == 2:
                entries.append((*parts, flag))  # JSON keys: "(1, 2)", "1,2", "1->2"
            else:
                raise ReplyError(f"the <feasibility> section has the key {key!r}; expected a pair of step ids like (1, 2)")
        return entries
    if isinstance(value, (list, tuple)):
        entries = []
        for item in value:
            if isinstance(item, dict) and {"from", "to"} <= set(item):
                entries.append((item["from"], item["to"], item.get("feasible", True)))
            elif isinstance(item, (list, tuple)) and len(item) in (2, 3):
                entries.append((item[0], item[1], item[2] if len(item) == 3 else True))
            else:
                raise ReplyError(f"the <feasibility> section has the entry {_quote(repr(item))}; "
                                 "expected (i, j): True/False")
        return entries
    raise ReplyError(f"the <feasibility> section must map step pairs to True/False, got {_quote(repr(value))}")


def _flag(value, pair: tuple[int, int]) -> bool:
    if isinstance(value, bool):
        return value
    word = str(value).strip().lower()
    if word in _TRUE_WORDS or word in _FALSE_WORDS:
        return word in _TRUE_WORDS
    raise ReplyError(f"the <feasibility> pair {pair} is {value!r}; expected True or False")


def _parse_feasibility(value, steps: list[tuple[int, str]], notes: list[str]) -> tuple[list[tuple[int, int]], bool]:
    """Feasible pairs and whether reversals are allowed (only forward pairs given)."""
    ids = [i for i, _ in steps]
    given: dict[tuple[int, int], bool] = {}
    for raw_i, raw_j, flag in _feasibility_entries(value):
        i = _step_id(raw_i, "the <feasibility> section", ids)
        j = _step_id(raw_j, "the <feasibility> section", ids)
        if i == j:
            notes.append(f"feasibility pair ({i}, {j}) ignored: staying in a step is always possible")
            continue
        feasible = _flag(flag, (i, j))
        if given.get((i, j), feasible) != feasible:
            raise ReplyError(f"the <feasibility> section gives the pair ({i}, {j}) as both True and False")
        given[(i, j)] = feasible
    allow_reversal = not any(i > j for i, j in given)
    expected = [(i, j) for i in ids for j in ids if (i < j or (i > j and not allow_reversal))]
    missing = [p for p in expected if p not in given]
    if missing:
        notes.append("feasibility pairs not given, taken as infeasible: " + ", ".join(map(str, missing)))
    if allow_reversal:
        notes.append("no backward pairs given: returning to an earlier step is feasible (the paper's convention)")
    return sorted(p for p, ok in given.items() if ok), allow_reversal


def _check_reachable(steps: list[tuple[int, str]], transitions: list[tuple[int, int]]) -> None:
    ids = [i for i, _ in steps]
    index = {s: k for k, s in enumerate(ids)}
    dist = shortest_paths(len(ids), {(index[i], index[j]) for i, j in transitions if i < j})
    if not np.isfinite(dist[0, -1]):
        feasible = ", ".join(map(str, transitions)) or "none"
        raise ReplyError(f"the <feasibility> section gives no path from step {ids[0]} ({steps[0][1]!r}) to the last "
                         f"step {ids[-1]} ({steps[-1][1]!r}); the feasible pairs are {feasible}")


# --- features and goals -----------------------------------------------------------------

def _parse_features(text: str, available, notes: list[str]) -> list[str]:
    try:
        value = _literal(text, "selected_features")
    except ReplyError:
        value = _names_in_brackets(_section(text, "selected_features"))
        if value is None:
            raise
        notes.append(f"the <selected_features> list is not a clean literal; read the names in it: {value}")
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ReplyError(f"the <selected_features> section must be a list of names, got {_quote(repr(value))}")
    features: list[str] = []
    for raw in value:
        name = raw.strip().strip("'\"` ")
        if name not in available:
            raise ReplyError(f"the <selected_features> section selects {raw!r}, which is not an available feature "
                             f"({', '.join(available)})")
        if name in features:
            notes.append(f"feature {name!r} selected twice; kept once")
        else:
            features.append(name)
    if not features:
        raise ReplyError("the <selected_features> section selects no feature")
    return features


def _names_in_brackets(body: str | None) -> list[str] | None:
    """Identifiers inside the first ``[...]``: the paper's own reply has ``' 'gripper_state''``."""
    match = re.search(r"\[(.*)\]", body or "", flags=re.S)
    if not match:
        return None
    inner = re.sub(r"#[^\n]*", "", match.group(1))
    return re.findall(r"[A-Za-z_][A-Za-z0-9_.]*", inner) or None


def _goal_entries(value) -> list[tuple[object, object]]:
    if isinstance(value, dict):
        return list(value.items())
    if isinstance(value, (list, tuple)):
        entries = []
        for n, item in enumerate(value):
            if isinstance(item, dict) and "feature" in item:
                entries.append((item.get("id", n + 1), item["feature"]))
            elif isinstance(item, str):
                entries.append((n + 1, item))
            else:
                raise ReplyError(f"the <goal> section has the entry {_quote(repr(item))}; "
                                 "expected {'id': ..., 'feature': ...}")
        return entries
    raise ReplyError(f"the <goal> section must be a list of {{'id', 'feature'}}, got {_quote(repr(value))}")


def _parse_goals(text: str, ids: list[int], available, features: list[str], notes: list[str]) -> list[str]:
    value = _literal(text, "goal", required=False)
    if value is None:
        notes.append("the reply has no <goal> section; the spec has no per-step goals")
        return []
    goals: dict[int, str] = {}
    for raw_id, feature in _goal_entries(value):
        step = _step_id(raw_id, "the <goal> section", ids)
        name = str(feature).strip().strip("'\"` ")
        if name not in available:
            raise ReplyError(f"the <goal> for step {step} is {feature!r}, which is not an available feature "
                             f"({', '.join(available)})")
        if goals.get(step, name) != name:
            raise ReplyError(f"the <goal> section gives step {step} two goals: {goals[step]!r} and {name!r}")
        goals[step] = name
        if name not in features:
            features.append(name)
            notes.append(f"goal feature {name!r} of step {step} was not selected; added it to the features")
    missing = [i for i in ids if i not in goals]
    if missing:
        raise ReplyError(f"the <goal> section has no goal for step(s) {', '.join(map(str, missing))}; "
                         "give one feature per step")
    return [goals[i] for i in ids]
