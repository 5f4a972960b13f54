"""Training variants as data: ``benchmarks/variants/<system>.yaml``, loaded and checked by ``load_variants``.

A variants file is a mapping with two keys::

    variants:              # in table order
      - name: madr-focus   # the run directories' and the records' key: never rename one
        method: madr       # a madr training method (METHODS)
        overrides: [train.collocation=boundary, mpc.start_states=boundary, mpc.label_loss=hinge]
        description: What the variant changes and why.
    comparisons:           # the claims a table tests: variant against a baseline
      - {variant: madr-focus, against: vanilla-band}

An override is ``madr train --set FIELD=VALUE``; ``FIELD=Nx`` (``mpc.samples=0.5x``) scales the preset's value
of ``SECTION.FIELD`` by N (``scale_overrides``). Every error is one line, a ``ValueError`` naming the file and
the field (``dubins6d.yaml: variants[3].method: unknown method 'mdr' (allowed: ...)``).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import yaml

VARIANTS_DIR = Path(__file__).resolve().parents[1] / "variants"
# madr.training.config.METHODS (tests/test_benchmarks.py keeps the two equal; importing madr here would load JAX)
METHODS = ("vanilla", "mpc", "madr", "isaacs")
FILE_KEYS = ("variants", "comparisons")
VARIANT_KEYS = ("name", "method", "overrides", "description")
COMPARISON_KEYS = ("variant", "against")
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


@dataclass(frozen=True)
class Variant:
    """A method and the config overrides of its runs; ``name`` keys its run directories and records."""
    name: str
    method: str
    overrides: tuple[str, ...]
    description: str


class Comparison(NamedTuple):
    """A claim a table tests: ``variant`` against the baseline ``against`` (unpacks as the pair)."""
    variant: str
    against: str


@dataclass(frozen=True)
class VariantFile:
    """A loaded variants file: ``variants`` by name in the file's order, and the comparisons."""
    path: Path
    variants: dict[str, Variant]
    comparisons: list[Comparison]


def _keys(where: str, item, allowed: tuple[str, ...]) -> None:
    if not isinstance(item, dict):
        raise ValueError(f"{where}: expected a mapping with the keys {', '.join(allowed)}, got {type(item).__name__}")
    unknown = [k for k in item if k not in allowed]
    if unknown:
        raise ValueError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(allowed)})")
    missing = [k for k in allowed if k not in item]
    if missing:
        raise ValueError(f"{where}: missing key {missing[0]!r} (required: {', '.join(allowed)})")


def _override(where: str, item) -> str:
    if not isinstance(item, str):
        raise ValueError(f"{where}: expected a FIELD=VALUE string, got {item!r}")
    key, eq, value = item.partition("=")
    if not eq or not key.strip():
        raise ValueError(f"{where}: {item!r} is not FIELD=VALUE (a madr train --set override)")
    if value.endswith("x"):
        try:
            float(value[:-1])
        except ValueError:
            raise ValueError(f"{where}: {item!r}: a value ending in 'x' scales the preset's, NUMBERx "
                             f"(e.g. mpc.samples=0.5x)") from None
        if len(key.split(".")) != 2:
            raise ValueError(f"{where}: {item!r}: a scaled override needs a SECTION.FIELD key")
    return item


def parse_variants(data, source: str = "variants") -> VariantFile:
    """Check the parsed YAML ``data`` of a variants file (``source`` names it in errors); see the module doc."""
    _keys(source, data, FILE_KEYS)
    if not isinstance(data["variants"], list) or not data["variants"]:
        raise ValueError(f"{source}: variants: expected a non-empty list of variants")
    variants: dict[str, Variant] = {}
    index: dict[str, int] = {}
    for i, item in enumerate(data["variants"]):
        where = f"{source}: variants[{i}]"
        _keys(where, item, VARIANT_KEYS)
        name = item["name"]
        if not isinstance(name, str) or not NAME.fullmatch(name):
            raise ValueError(f"{where}.name: {name!r} is not a name (letters, digits, '.', '_', '-'; no comma)")
        if name in variants:
            raise ValueError(f"{where}.name: duplicate variant {name!r} (also variants[{index[name]}])")
        if item["method"] not in METHODS:
            raise ValueError(f"{where}.method: unknown method {item['method']!r} (allowed: {', '.join(METHODS)})")
        if not isinstance(item["overrides"], list):
            raise ValueError(f"{where}.overrides: expected a list of FIELD=VALUE strings, got {item['overrides']!r}")
        overrides = tuple(_override(f"{where}.overrides[{j}]", o) for j, o in enumerate(item["overrides"]))
        if not isinstance(item["description"], str) or not item["description"].strip():
            raise ValueError(f"{where}.description: expected a non-empty string")
        variants[name] = Variant(name, item["method"], overrides, " ".join(item["description"].split()))
        index[name] = i
    if not isinstance(data["comparisons"], list):
        raise ValueError(f"{source}: comparisons: expected a list of {{variant: NAME, against: NAME}}")
    comparisons = []
    for i, item in enumerate(data["comparisons"]):
        where = f"{source}: comparisons[{i}]"
        _keys(where, item, COMPARISON_KEYS)
        for k in COMPARISON_KEYS:
            if item[k] not in variants:
                raise ValueError(f"{where}.{k}: unknown variant {item[k]!r}")
        comparisons.append(Comparison(item["variant"], item["against"]))
    return VariantFile(Path(source), variants, comparisons)


def load_variants(path: Path | str) -> VariantFile:
    """Read and check a variants file: a name (``"dubins6d"``, from ``VARIANTS_DIR``) or a path."""
    path = Path(path)
    if path.suffix != ".yaml":
        path = VARIANTS_DIR / f"{path}.yaml"
    if not path.exists():
        have = ", ".join(sorted(p.stem for p in VARIANTS_DIR.glob("*.yaml")))
        raise ValueError(f"{path}: no such variants file (in {VARIANTS_DIR}: {have or 'none'})")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path.name}: not YAML: {' '.join(str(e).split())}") from None
    checked = parse_variants(data, path.name)
    return VariantFile(path, checked.variants, checked.comparisons)


def scale_overrides(overrides, preset: dict) -> list[str]:
    """``field=2x`` scales the preset's value of ``field`` (``preset``: the config as a dict, sections of fields;
    an integer stays an integer, at least 1); other overrides pass unchanged."""
    out = []
    for item in overrides:
        key, value = item.split("=", 1)
        if value.endswith("x"):
            section, name = key.split(".")
            scaled = preset[section][name] * float(value[:-1])
            value = str(max(1, int(round(scaled)))) if isinstance(preset[section][name], int) else str(scaled)
        out.append(f"{key}={value}")
    return out
