"""Turn pydantic's validation errors into plain-word problems at YAML positions.

pydantic reports a ``loc`` such as ``('forces', 2, 'spring', 'ks')``: the ``'spring'`` segment is
the discriminator's tag, not a key of the file, and a union adds a segment per branch
(``'bool'``, ``'SpringParamsSpec'``). We walk the loc along the data the user wrote, keep the
segments that are really there, and word the message for a person ("did you mean", allowed values).
"""

from __future__ import annotations

import heapq
import types
import typing
from collections import Counter
from typing import Any, Literal, Union

from pydantic import BaseModel, ValidationError

from pbmsim.errors import Problem, did_you_mean, shown
from pbmsim.scene.document import LoadedDocument


class Suggestions:
    """"did you mean" over one fixed set of words, for many messages: each costs about the same
    whatever the number of words, and after ``budget`` of them the rest get none.

    Up to ``SHORTLIST`` words are compared with each query as ``did_you_mean`` does. Among more,
    only the ``SHORTLIST`` sharing the most character pairs with the query are (an index of the
    pairs is built at the first query, once), and only the rarer pairs' words are counted."""

    SHORTLIST = 32
    #: Index entries one query may visit (its rarest pairs first).
    VISITS = 20_000

    def __init__(self, words: typing.Iterable[str], budget: int):
        self.words = list(dict.fromkeys(words))
        self.budget = budget
        self._pairs: dict[str, list[int]] | None = None

    def __call__(self, word: str) -> str:
        """`` (did you mean 'x'?)``, or an empty string (also once the budget is spent)."""
        if self.budget <= 0:
            return ""
        self.budget -= 1
        if len(self.words) <= self.SHORTLIST:
            return did_you_mean(word, self.words)
        return did_you_mean(word, self._shortlist(str(word)))

    def _shortlist(self, word: str) -> list[str]:
        if self._pairs is None:
            self._pairs = {}
            for k, w in enumerate(self.words):
                for pair in _pairs(w):
                    self._pairs.setdefault(pair, []).append(k)
        postings = sorted((self._pairs.get(pair, []) for pair in _pairs(word)), key=len)
        counts: Counter = Counter()
        visits = 0
        for posting in postings:
            if visits + len(posting) > self.VISITS and counts:
                break
            counts.update(posting[: self.VISITS])
            visits += len(posting)
        best = heapq.nlargest(self.SHORTLIST, counts.items(), key=lambda item: (item[1], -item[0]))
        return [self.words[k] for k, _ in best]


def _pairs(word: str) -> set[str]:
    padded = f"^{word}$"
    return {padded[i : i + 2] for i in range(len(padded) - 1)}


def _unwrap(annotation: Any) -> Any:
    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _members(annotation: Any) -> list[Any]:
    annotation = _unwrap(annotation)
    if typing.get_origin(annotation) in (Union, types.UnionType):
        out: list[Any] = []
        for arg in typing.get_args(annotation):
            out.extend(_members(arg))
        return out
    return [annotation]


def _model_for(annotation: Any, data: Any) -> type[BaseModel] | None:
    """The model that validates ``data`` under ``annotation`` (choosing a union member by tag)."""
    models = [m for m in _members(annotation) if isinstance(m, type) and issubclass(m, BaseModel)]
    if len(models) == 1:
        return models[0]
    for model in models:
        for tag in ("type", "kind"):
            field = model.model_fields.get(tag)
            if field and isinstance(data, dict) and data.get(tag) in typing.get_args(field.annotation):
                if tag == "type" and "kind" in data and model.model_fields.get("kind") is not None:
                    if data.get("kind") not in typing.get_args(model.model_fields["kind"].annotation):
                        continue
                return model
    return None


def _item_annotation(annotation: Any) -> Any:
    for member in _members(annotation):
        if typing.get_origin(member) is list:
            return typing.get_args(member)[0]
        if typing.get_origin(member) is dict:
            return typing.get_args(member)[1]
    return None


class _Walk:
    """Follows a pydantic loc through the user's data and the spec's types together.

    After the walk, ``path`` holds the segments that exist in the file, ``field`` the last field
    name met, ``model`` the model that owns ``field`` and ``annotation`` the field's type."""

    def __init__(self, root: type[BaseModel], data: Any, loc: tuple):
        self.path: list[Any] = []
        self.owner: type[BaseModel] | None = root
        self.annotation: Any = root
        self.field: str | int | None = None
        self.union_path: tuple | None = None
        node, current = data, root
        for segment in loc:
            fields = current.model_fields if current is not None else {}
            if isinstance(segment, int) and isinstance(node, list) and 0 <= segment < len(node):
                self.path.append(segment)
                node = node[segment]
                self.annotation = _item_annotation(self.annotation)
                current = _model_for(self.annotation, node)
            elif isinstance(segment, str) and isinstance(node, dict) and segment in node:
                self.path.append(segment)
                self.owner, self.field = current, segment
                self.annotation = fields[segment].annotation if segment in fields else _item_annotation(self.annotation)
                node = node[segment]
                current = _model_for(self.annotation, node)
            elif isinstance(segment, str) and isinstance(node, dict) and (
                node.get("type") == segment or node.get("kind") == segment
            ):
                continue  # a discriminator's tag: pydantic's, not the file's
            elif isinstance(segment, str) and segment in fields:
                self.owner, self.field = current, segment  # a missing field
                self.annotation = fields[segment].annotation
                break
            elif isinstance(segment, str) and len(_members(self.annotation)) > 1 and self.union_path is None:
                self.union_path = tuple(self.path)  # a union branch name such as 'bool' or 'list[str]'
            else:
                self.owner, self.field = current, segment
                break
        self.model = current


def _tags(annotation: Any, tag: str) -> list[str]:
    """The values a discriminated union's ``tag`` field may take."""
    out: list[str] = []
    for model in _members(annotation):
        if isinstance(model, type) and issubclass(model, BaseModel) and tag in model.model_fields:
            out.extend(str(v) for v in typing.get_args(model.model_fields[tag].annotation))
        elif typing.get_origin(_unwrap(model)) in (Union, types.UnionType):
            out.extend(_tags(model, tag))
    return list(dict.fromkeys(out))


def _literal_choices(annotation: Any) -> list[str]:
    for member in _members(annotation):
        if typing.get_origin(member) is Literal:
            return [repr(v) if not isinstance(v, str) else v for v in typing.get_args(member)]
    return []


def _describe(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null (empty)"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, str):
        return f"the text '{shown(value)}'"
    if isinstance(value, int) and abs(value) >= 10**16:
        return f"{float(value):.6g}"
    return shown(repr(value))


_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "a whole number",
    "int_from_float": "a whole number",
    "string_type": "text",
    "bool_type": "true or false",
    "list_type": "a list",
    "dict_type": "a mapping",
    "model_type": "a mapping",
    "model_attributes_type": "a mapping",
}


def _word(error: dict, walk: _Walk, field_label: str) -> str:
    kind = error["type"]
    ctx = error.get("ctx") or {}
    given = error.get("input")
    if kind == "missing":
        return f"missing required field '{walk.field}'; add it"
    if kind == "extra_forbidden":
        allowed = sorted(walk.owner.model_fields) if walk.owner else []
        hint = did_you_mean(walk.field, allowed)
        listing = f" (allowed: {', '.join(allowed)})" if allowed else ""
        return f"unknown field '{shown(walk.field, 64)}'{hint}{listing}"
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        tag = ctx.get("discriminator", "'type'").strip("'")
        expected = [t.strip().strip("'") for t in str(ctx.get("expected_tags", "")).split(",") if t.strip()]
        expected = expected or _tags(walk.annotation, tag)
        if kind == "union_tag_not_found":
            return f"missing '{tag}'; give one of: {', '.join(expected)}"
        got = ctx.get("tag")
        return f"unknown {tag} '{shown(got)}'{did_you_mean(got, expected)}; give one of: {', '.join(expected)}"
    if kind == "literal_error":
        choices = _literal_choices(walk.annotation) or [ctx.get("expected", "")]
        hint = did_you_mean(given, choices) if isinstance(given, str) else ""
        return f"{field_label} must be one of {', '.join(choices)}; got {_describe(given)}{hint}"
    if kind in _EXPECTED:
        return f"{field_label} must be {_EXPECTED[kind]}; got {_describe(given)}"
    if kind == "value_error":
        return f"{field_label} {str(ctx.get('error', error['msg']))}; got {_describe(given)}"
    if kind == "finite_number":
        return f"{field_label} must be a finite number; got {given!r}"
    bounds = {
        "greater_than": ("greater than", "gt"),
        "greater_than_equal": ("at least", "ge"),
        "less_than": ("less than", "lt"),
        "less_than_equal": ("at most", "le"),
    }
    if kind in bounds:
        words, key = bounds[kind]
        return f"{field_label} must be {words} {ctx.get(key):g}; got {_describe(given)}"
    if kind in ("too_short", "too_long"):
        if isinstance(given, list) and walk.annotation is not None:
            lo, hi = ctx.get("min_length"), ctx.get("max_length")
            if kind == "too_long" and ctx.get("max_length") == 3:
                return f"{field_label} must have 2 or 3 components (`dim` of them); got {len(given)}"
            if kind == "too_short" and ctx.get("min_length") == 2 and len(given) < 2:
                return f"{field_label} must have 2 or 3 components (`dim` of them); got {len(given)}"
            if hi is None:
                return f"{field_label} has {len(given)} items; give at least {lo}"
            return f"{field_label} has {len(given)} items; expected between {lo} and {hi}"
        return f"{field_label} is too {'short' if kind == 'too_short' else 'long'}: {error['msg']}"
    if kind == "string_pattern_mismatch":
        return (
            f"'{shown(given, 64)}' is not a valid name: start with a letter or '_', then letters, digits, "
            "'_' or '-' (at most 64 characters)"
        )
    if kind == "string_too_long":
        return f"{field_label} is too long: at most {ctx.get('max_length')} characters"
    return f"{field_label}: {error['msg']}"


def first_mistake(exc: ValidationError, model: type[BaseModel], data: dict) -> tuple[tuple, str]:
    """The location and the plain-word message of the first error of validating ``data`` as
    ``model`` (for values that come from no file, such as a timeline's new values)."""
    first = exc.errors(include_url=False)[0]
    walk = _Walk(model, data, tuple(first["loc"]))
    return tuple(first["loc"]), _word(first, walk, _label(walk))


def problems_from_validation(
    exc: ValidationError, doc: LoadedDocument, root: type[BaseModel]
) -> list[Problem]:
    """One plain-word problem per distinct mistake, placed where it is in the YAML."""
    problems: dict[tuple, Problem] = {}
    unions: dict[tuple, list[tuple[_Walk, dict]]] = {}
    for error in exc.errors(include_url=False):
        walk = _Walk(root, doc.data, tuple(error["loc"]))
        if walk.union_path is not None:
            unions.setdefault(walk.union_path, []).append((walk, error))
            continue
        problems[(tuple(walk.path), error["type"], str(walk.field))] = _problem(error, walk, doc)
    for union_path, branches in unions.items():
        # One union, one message: a branch that looked inside the value (the mapping form's `ks`)
        # says more than "expected a boolean" from the branch that did not fit at all.
        inner = [(w, e) for w, e in branches if len(w.path) > len(union_path)]
        # A branch of the value's own type refused its value (a selector too long): say that.
        inner = inner or [(w, e) for w, e in branches if not e["type"].endswith("_type")]
        if inner:
            for walk, error in inner:
                problems[(tuple(walk.path), error["type"], str(walk.field))] = _problem(error, walk, doc)
        else:
            walk = branches[0][0]
            label = _label(walk)
            problems[(union_path, "union")] = Problem(
                doc.position(union_path), f"{label} has the wrong form; {_union_form(walk)}"
            )
    return list(problems.values())


def _label(walk: _Walk) -> str:
    if walk.path and isinstance(walk.path[-1], int) and isinstance(walk.field, str):
        return f"entry {walk.path[-1] + 1} of '{shown(walk.field, 64)}'"
    return f"'{shown(walk.field, 64)}'" if isinstance(walk.field, str) else "this value"


def _problem(error: dict, walk: _Walk, doc: LoadedDocument) -> Problem:
    label = _label(walk)
    position = doc.position(tuple(walk.path), key=error["type"] == "extra_forbidden")
    return Problem(position, _word(error, walk, label))


def _union_form(walk: _Walk) -> str:
    names = {str(m) for m in _members(walk.annotation)}
    if any("SpringParamsSpec" in n for n in names):
        return "give true, false, or a mapping with ks and kd"
    if any("list" in n for n in names):
        return "give a selector such as `rope[0]` or a list of selectors"
    return "check the scene format reference"
