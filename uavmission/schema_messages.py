"""Messages for pydantic validation errors of a TOML or JSON document: each
names the key as the user wrote it (``uav[1] ('uav2').speed_min_m_s``), the
value (long ones summarised) and what is allowed; an unknown key lists the
keys allowed there.  Used by :mod:`uavmission.scenario`."""

from __future__ import annotations

import typing
from typing import Any

from pydantic import BaseModel, ValidationError

__all__ = ["format_errors"]


def _tag_models(annotation: Any) -> dict[str, type[BaseModel]]:
    """The members of a union discriminated by a ``source`` literal, by tag."""
    out = {}
    for a in typing.get_args(annotation):
        if isinstance(a, type) and issubclass(a, BaseModel) and "source" in a.model_fields:
            for tag in typing.get_args(a.model_fields["source"].annotation):
                out[tag] = a
        else:
            out.update(_tag_models(a))
    return out


def _loc_str(loc: tuple, raw: Any, tags: set[str]) -> str:
    parts: list[str] = []
    node = raw
    for item in loc:
        if isinstance(item, int):
            name = node[item].get("name") if isinstance(node, list) and item < len(node) and isinstance(node[item], dict) else None
            parts[-1] = parts[-1] + (f"[{item}]" if name is None else f"[{item}] ({name!r})")
            node = node[item] if isinstance(node, list) and item < len(node) else None
        else:
            if isinstance(node, dict) and item not in node and item in tags:
                continue  # pydantic's tag of a discriminated union, not a key
            parts.append(str(item))
            node = node.get(item) if isinstance(node, dict) else None
    return ".".join(parts) if parts else "(top level)"


def _inner_model(annotation: Any, node: Any):
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    tagged = _tag_models(annotation)
    if tagged:
        return tagged.get(node.get("source") if isinstance(node, dict) else None)
    for a in typing.get_args(annotation):
        inner = _inner_model(a, node)
        if inner is not None:
            return inner
    return None


def _allowed_keys(root: type[BaseModel], loc: tuple, raw: Any, tags: set[str]) -> list[str]:
    model: Any = root
    node = raw
    for item in loc[:-1]:
        if isinstance(item, int):
            node = node[item] if isinstance(node, list) else None
            continue
        if item in tags:
            continue
        if model is None:
            return []
        field = model.model_fields.get(item) if hasattr(model, "model_fields") else None
        node = node.get(item) if isinstance(node, dict) else None
        if field is None:
            return []
        model = _inner_model(field.annotation, node)
    if model is None or not hasattr(model, "model_fields"):
        return []
    return sorted(model.model_fields)


def _all_tags(model: type[BaseModel]) -> set[str]:
    tags: set[str] = set()
    for f in model.model_fields.values():
        tags |= set(_tag_models(f.annotation))
    return tags


def format_errors(label: str, exc: ValidationError, raw: Any, *, root: type[BaseModel], prefix: str = "") -> str:
    """One line per error of ``exc``, raised validating ``raw`` against ``root``."""
    tags = _all_tags(root)
    lines = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        where = _loc_str(loc, raw, tags)
        if prefix:
            where = f"{prefix}.{where}"
        kind = err["type"]
        msg = err["msg"].removeprefix("Value error, ")
        if kind == "extra_forbidden":
            allowed = _allowed_keys(root, loc, raw, tags)
            hint = f"; allowed keys here: {', '.join(allowed)}" if allowed else ""
            lines.append(f"{label}: unknown key {where!r}{hint}")
        elif kind == "missing":
            lines.append(f"{label}: missing key {where!r}")
        elif kind in ("union_tag_invalid", "union_tag_not_found"):
            got = err.get("input", {}).get("source") if isinstance(err.get("input"), dict) else None
            lines.append(f"{label}: {where}.source: must be " + " or ".join(f'"{t}"' for t in sorted(tags))
                         + f" (got {got!r})")
        elif err.get("input") is not None and not isinstance(err["input"], dict):
            shown = repr(err["input"])
            if len(shown) > 120:  # a long list: its length says enough
                n = f"{len(err['input'])} items, " if isinstance(err["input"], (list, tuple)) else ""
                shown = f"{shown[:60]}... ({n}{len(shown)} characters)"
            lines.append(f"{label}: {where} = {shown}: {msg}")
        elif loc:
            lines.append(f"{label}: {where}: {msg}")
        else:
            lines.append(f"{label}: {msg}")
    return "\n".join(lines)
