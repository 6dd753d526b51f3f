"""Reading a scenario: YAML in, overrides applied, validated into a :class:`Scenario`."""

from __future__ import annotations

import copy
import functools
import json
import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .errors import format_validation_error
from .models import RateTable, Scenario, ScenarioError
from .rate_table import load_rate_table
from .yaml_io import load_file, load_text


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value as YAML (so ``0.2``, ``[1, 2]`` and ``{m: 0.1}`` all work).

    The same bounded reader as for files: no alias bombs, no duplicate keys.
    """
    return load_text(text, "--set")


def _union_tag(dotted: list[str]) -> str | None:
    """The discriminator key if ``dotted`` names a tagged union of blocks (``rate``: ``kind``)."""
    model: Any = Scenario
    for i, part in enumerate(dotted):
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        if i == len(dotted) - 1:
            return info.discriminator if isinstance(info.discriminator, str) else None
        model = info.annotation
    return None


def _merge(old: Any, new: Any, dotted: list[str]) -> Any:
    """A mapping given for a block merges into it, key by key; anything else replaces.

    A mapping that switches a tagged union to another kind (``rate={kind: step, ...}``
    over a ``kind: paper`` rate) replaces the block: the other kind's keys would not fit.
    """
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return new
    tag = _union_tag(dotted)
    if tag is not None and tag in new and new[tag] != old.get(tag):
        return new
    out = dict(old)
    for key, value in new.items():
        out[key] = _merge(old[key], value, [*dotted, str(key)]) if key in old else value
    return out


def _child(node: Any, part: str, dotted: str) -> tuple[Any, Any]:
    """The container and index under which ``part`` lives in ``node`` (a block or a list)."""
    if isinstance(node, list):
        if not part.isdigit() or int(part) >= len(node):
            raise ScenarioError(f"{dotted}: {part!r} is not an item of a list of {len(node)}")
        return node, int(part)
    if not isinstance(node, dict):
        raise ScenarioError(f"{dotted}: {part} is not inside a block")
    return node, part


def apply_overrides(raw: dict, overrides: dict[str, Any]) -> dict:
    """Return a copy of ``raw`` with each dotted key set (``plant.m`` -> raw['plant']['m']).

    A mapping value merges into the block already there (``plant.orbit={semi_major: 2e-6}``
    keeps the orbit's other keys); a number index walks a list (``plant.events.0.time_s``).
    """
    out = copy.deepcopy(raw)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        if not all(parts):
            raise ScenarioError(f"{dotted}: not a dotted key (block.field)")
        node = out
        for part in parts[:-1]:
            holder, index = _child(node, part, dotted)
            child = holder.get(index) if isinstance(holder, dict) else holder[index]
            if child is None and isinstance(holder, dict):
                child = holder[index] = {}
            if not isinstance(child, (dict, list)):
                raise ScenarioError(f"{dotted}: {part} is not a block")
            node = child
        holder, index = _child(node, parts[-1], dotted)
        old = holder.get(index) if isinstance(holder, dict) else holder[index]
        holder[index] = _merge(old, copy.deepcopy(value), parts)
    return out


_DOTTED = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*$")


def split_override(item: str) -> tuple[str, Any]:
    """``"plant.m=1e-7"`` -> ``("plant.m", 1e-7)``."""
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set: expected dotted.key=value, got {item!r}")
    if not _DOTTED.match(key):
        raise ScenarioError(f"--set: {key!r} is not a dotted key (block.field)")
    return key, parse_value(value)


def read_yaml(path: Path, what: str = "scenario") -> dict:
    """Read a non-empty YAML mapping through the bounded reader; any problem is one line."""
    return load_file(path, what)


def build_scenario(raw: dict, source: str = "scenario") -> Scenario:
    """Validate a raw mapping; bad input raises ScenarioError with one line."""
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, source, raw)) from None


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> tuple[Scenario, Path]:
    """Read, override and validate a scenario file.

    Returns the scenario and the folder relative paths inside it resolve against.
    """
    path = Path(path)
    raw = apply_overrides(read_yaml(path), overrides or {})
    base = path.resolve().parent
    return resolve_scenario(raw, base, str(path)), base


def resolve_scenario(raw: dict, base_dir: Path, source: str) -> Scenario:
    """Validate a raw scenario whose relative paths (the rate table) are relative to base_dir."""
    scenario = build_scenario(raw, source)
    if isinstance(scenario.rate, RateTable):
        table = Path(scenario.rate.file)
        table = table if table.is_absolute() else base_dir / table
        if not table.is_file():
            raise ScenarioError(f"{source}: rate.file: {table}: no such file")
        # The stored scenario must stand alone, so the table path is made absolute.
        scenario.rate.file = str(table)
        load_rate_table(scenario.rate.file)  # a malformed table is bad input now, not mid-run
    return scenario


def scenario_yaml(scenario: Scenario) -> str:
    """The resolved scenario as YAML text (what is stored in every output file).

    The text of ``yaml.safe_dump`` of the whole mapping, written block by block: PyYAML's
    emitter costs ~10 ms a scenario, and the runs of a sweep share all blocks but a few (the
    seed, the swept keys), so each block's text is kept (``_block_yaml``).
    """
    return "".join(_block_yaml(json.dumps({k: v})) for k, v in scenario.model_dump(mode="json").items())


@functools.lru_cache(maxsize=512)
def _block_yaml(block_json: str) -> str:
    """One top-level block as YAML (from its JSON: the cache's key)."""
    return yaml.safe_dump(json.loads(block_json), sort_keys=False)
