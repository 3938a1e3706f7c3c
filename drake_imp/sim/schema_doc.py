"""The scenario file's JSON Schema and its key reference, generated from the pydantic models
(``drake_imp.sim.schema``, ``drake_imp.control.config``; the study file's in
``drake_imp.studies.schema``).

- ``json_schema(root)``: a JSON Schema (draft 2020-12) of a file. For an experiment file the
  base and each case are partial (a case overrides the base key by key; a ``null`` switches a
  part off; a required key may come from the other), a file without ``cases`` is one full
  scenario. Tagged variants (``type``, ``shape``, ``model``) pick their keys by the tag, as
  the loader does. Editors read it through yaml-language-server (``# yaml-language-server:
  $schema=...`` on a file's first line).
- ``key_reference(schema, ...)``: the reference of every key path (``controller.ismc.d_max``)
  with its type, default, unit and description, as Markdown.

A field's description is its attribute docstring; one that starts with ``[unit]`` gives the
reference its unit column. ``tools/generate_reference.py`` writes the shipped files; a test
fails when they are stale.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pydantic
from pydantic.json_schema import GenerateJsonSchema, NoDefault

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "schemas"
DRAFT = "https://json-schema.org/draft/2020-12/schema"
_UNIT = re.compile(r"^\[([^\]]+)\]\s*")


class _WithFactoryDefaults(GenerateJsonSchema):
    """Pydantic's generator, with the defaults that come from a ``default_factory`` too (a
    list, a config object; a Drake config dataclass as its fields), and no per-field
    ``title`` (the key is its name)."""

    def get_default_value(self, schema):
        factory = schema.get("default_factory")
        if factory is not None and not schema.get("default_factory_takes_data"):
            value = factory()
            fields = getattr(type(value), "__fields__", None)
            if isinstance(fields, tuple):                 # a Drake config dataclass
                value = {f.name: getattr(value, f.name) for f in fields}
            try:
                return pydantic.TypeAdapter(Any).dump_python(value, mode="json")
            except Exception:       # noqa: BLE001 - a default that has no JSON form
                return NoDefault
        return super().get_default_value(schema)

    def field_title_should_be_set(self, schema) -> bool:
        return False


def _model_schema(tp) -> Dict[str, Any]:
    return pydantic.TypeAdapter(tp).json_schema(schema_generator=_WithFactoryDefaults)


def _refs(node: Any, rename) -> Any:
    """``node`` with every ``$ref`` passed through ``rename``."""
    if isinstance(node, dict):
        return {k: (rename(v) if k == "$ref" else _refs(v, rename)) for k, v in node.items()}
    if isinstance(node, list):
        return [_refs(v, rename) for v in node]
    return node


def _partial(node: Any) -> Any:
    """``node`` with no ``required`` keys (at every depth, tag conditions excepted); a tagged
    mapping without its tag may be any variant (a case inherits the base's tag)."""
    if isinstance(node, dict):
        if "x-tagged" in node:
            node = copy.deepcopy(node)
            members = list(node["x-tagged"]["variants"].values())
            for rule in node["allOf"]:
                if "not" in rule["if"]:
                    rule["then"] = {"anyOf": members}
        out = {}
        for k, v in node.items():
            if k == "required" and "properties" in node and not _is_tag_test(node):
                continue
            out[k] = _partial(v) if k != "if" else v
        return out
    if isinstance(node, list):
        return [_partial(v) for v in node]
    return node


def _is_tag_test(node: dict) -> bool:
    return all("const" in p for p in node.get("properties", {}).values())


def experiment_schema(title: str, description: str, file_description: Dict[str, str]
                      ) -> Dict[str, Any]:
    """The JSON Schema of an experiment file (a base scenario and named cases)."""
    from drake_imp.sim.schema import Scenario
    full = _model_schema(Scenario)
    defs = full.pop("$defs")
    suffix = "_partial"
    partial_defs = {name + suffix: _partial(_refs(d, lambda r: r + suffix))
                    for name, d in defs.items()}
    scenario = {k: v for k, v in full.items() if k != "title"}
    base = _partial(_refs(copy.deepcopy(scenario), lambda r: r + suffix))
    case = {"description": file_description["case"],
            "anyOf": [{"$ref": "#/$defs/Case"}, {"type": "null"}]}
    base["properties"].update({
        "cases": {"type": "object", "description": file_description["cases"],
                  "additionalProperties": case},
        "baseline": {"type": "string", "description": file_description["baseline"]}})
    return {"$schema": DRAFT, "title": title, "description": description,
            "type": "object",
            "if": {"required": ["cases"]},
            "then": {"$ref": "#/$defs/ExperimentBase"},
            "else": {"$ref": "#/$defs/Scenario"},
            "$defs": {"Scenario": scenario, "ExperimentBase": base,
                      "Case": _partial(_refs(copy.deepcopy(scenario), lambda r: r + suffix)),
                      **defs, **partial_defs}}


EXPERIMENT_KEYS = {
    "cases": "Named cases: each overrides the base key by key (mappings merge, lists and "
             "values replace, null switches a part off). Default: one case, main.",
    "case": "A case: a partial scenario merged over the base (null or {}: the base as it is).",
    "baseline": "The case that deviations (max_dev_m, ...) are measured against.",
}


def scenario_json_schema() -> Dict[str, Any]:
    """The JSON Schema of a scenario (experiment) file."""
    return experiment_schema(
        "drake-imp scenario",
        "An experiment: a base scenario (every key below) and named cases that override it. "
        "Units are SI. Reference: docs/reference/scenario.md.", EXPERIMENT_KEYS)


def shipped_schema_path(kind: str) -> Path:
    """The package's generated schema file of ``kind`` (scenario or study)."""
    return SCHEMA_DIR / f"{kind}.schema.json"


def dumps(schema: Dict[str, Any]) -> str:
    """The schema as the shipped file holds it (stable key order)."""
    return json.dumps(schema, indent=1, sort_keys=False, ensure_ascii=False) + "\n"


# --------------------------------------------------------------------------- the reference
class _Walker:
    """Turns a JSON Schema into reference rows: (path, type, default, unit, description),
    in sections (one per top-level key, one per tagged variant)."""

    def __init__(self, schema: Dict[str, Any]):
        self.defs = schema.get("$defs", {})
        self.sections: List[Tuple[str, str, List[tuple]]] = []
        self.seen: Dict[str, str] = {}       # a tagged union documented once: its path
        self.aliases: Dict[str, str] = {}    # a path whose keys are another's (seen)

    def resolve(self, node: Dict[str, Any]) -> Dict[str, Any]:
        while "$ref" in node:
            extra = {k: v for k, v in node.items() if k != "$ref"}
            node = {**self.defs[node["$ref"].rsplit("/", 1)[1]], **extra}
        return node

    def _inner(self, node: Dict[str, Any]) -> List[Tuple[Dict[str, Any], str]]:
        """The object nodes behind a value, each with its path suffix: itself, a list's
        items ([]), a mapping's values (.<name>), the members of a union (one when they
        are the same object, alone or as a list of it); [] for a plain value."""
        node = self.resolve(node)
        if "x-tagged" in node or "properties" in node:
            return [(node, "")]
        if node.get("type") == "array" and isinstance(node.get("items"), dict):
            return [(n, "[]" + sfx) for n, sfx in self._inner(node["items"])]
        if isinstance(node.get("additionalProperties"), dict):
            return [(n, ".<name>" + sfx) for n, sfx in self._inner(node["additionalProperties"])]
        for key in ("anyOf", "oneOf"):
            objects = [i for m in node.get(key, []) for i in self._inner(m)]
            if len({json.dumps(o[0], sort_keys=True) for o in objects}) == 1:
                return objects[:1]
            if objects:
                return objects
        return []

    def type_of(self, node: Dict[str, Any]) -> str:
        node = self.resolve(node)
        if "x-tagged" in node:
            t = node["x-tagged"]
            return f"mapping by `{t['key']}`"
        if "properties" in node:
            props, required = node["properties"], node.get("required", [])
            if len(props) == 1 and required == list(props):
                return f"`{{{required[0]}: ...}}`"
            return "mapping"
        if "const" in node:
            return f"`{json.dumps(node['const'])}`"
        if "enum" in node:
            return "one of " + ", ".join(f"`{v}`" for v in node["enum"])
        for key in ("anyOf", "oneOf"):
            if key in node:
                members = node[key]
                if any(m.get("type") == "null" for m in members):
                    rest = [m for m in members if m.get("type") != "null"]
                    return " or ".join(self.type_of(m) for m in rest) + " or `null`"
                return " or ".join(self.type_of(m) for m in members)
        kind = node.get("type")
        if kind == "array":
            items = node.get("items", {})
            n_min, n_max = node.get("minItems"), node.get("maxItems")
            size = f"{n_min} " if n_min is not None and n_min == n_max else ""
            return f"list of {size}{self.type_of(items) if items else 'values'}"
        if kind == "object":
            values = node.get("additionalProperties")
            return ("mapping name → " + self.type_of(values)) if isinstance(values, dict) \
                else "mapping"
        bounds = []
        for k, sym in (("exclusiveMinimum", ">"), ("minimum", "≥"), ("exclusiveMaximum", "<"),
                       ("maximum", "≤")):
            if k in node:
                bounds.append(f"{sym} {node[k]:g}")
        return (kind or "any") + (" " + ", ".join(bounds) if bounds else "")

    @staticmethod
    def default_of(node: Dict[str, Any]) -> str:
        if "default" not in node:
            return ""
        d = node["default"]
        if isinstance(d, dict):
            return "(below)" if d else "`{}`"
        text = json.dumps(d, default=str).replace("Infinity", ".inf")
        text = re.sub(r"\b(\d+)0{6,}\.0\b", lambda m: f"{float(m.group(0)):g}", text)
        return f"`{text}`" if len(text) <= 40 else "(long)"

    def rows(self, node: Dict[str, Any], path: str, out: List[tuple]) -> None:
        node = self.resolve(node)
        if "x-tagged" in node:
            tag = node["x-tagged"]
            ident = json.dumps(tag, sort_keys=True)
            if ident in self.seen:
                self.aliases[path] = self.seen[ident]
                self.sections.append((f"`{path}`", f"The keys of `{self.seen[ident]}`, by "
                                      f"`{tag['key']}` (above).", []))
                return
            self.seen[ident] = path
            for name in node["properties"][tag["key"]]["enum"]:
                variant = self.resolve(tag["variants"][name])
                default = " (the default)" if name == tag["default"] else ""
                title = f"`{path}` with `{tag['key']}: {name}`{default}"
                sub: List[tuple] = []
                self.sections.append((title, variant.get("description", ""), sub))
                self.rows(variant, path, sub)
            return
        for key, sub_node in node.get("properties", {}).items():
            p = f"{path}.{key}" if path else key
            desc = self.resolve(sub_node).get("description", "") if "$ref" in sub_node \
                and "description" not in sub_node else sub_node.get("description", "")
            unit = ""
            m = _UNIT.match(desc)
            if m:
                unit, desc = m.group(1), desc[m.end():]
            out.append((p, self.type_of(sub_node), self.default_of(sub_node), unit, desc))
            for inner, suffix in self._inner(sub_node):
                self.rows(inner, p + suffix, out)


def md_text(text: str) -> str:
    """Docstring text as one line of Markdown: ``code`` as `code`, | and < > escaped outside
    code (a table cell; ``<limit effort>`` is no HTML tag)."""
    parts = " ".join(text.replace("``", "`").split()).split("`")
    for i in range(0, len(parts), 2):
        parts[i] = parts[i].replace("<", "&lt;").replace(">", "&gt;")
    return "`".join(parts).replace("|", "\\|")


_cell = md_text


def key_reference(schema: Dict[str, Any], title: str, intro: str,
                  root: Optional[Dict[str, Any]] = None) -> str:
    """The Markdown reference of every key path of ``root`` (default: the schema itself)."""
    w = _Walker(schema)
    node = w.resolve(root if root is not None else schema)
    top: List[tuple] = []
    body: List[str] = []
    for key, sub_node in node.get("properties", {}).items():
        rows: List[tuple] = []
        start = len(w.sections)
        w.rows({"properties": {key: sub_node}}, "", rows)
        if len(rows) == 1 and len(w.sections) == start:
            top += rows                     # a plain value: the top-level table
            continue
        body += [f"## `{key}`", ""]
        desc = w.resolve(sub_node).get("description")
        if desc and "$ref" in sub_node:
            body += [_cell(desc), ""]
        body += _table(rows)
        for sec_title, sec_desc, sec_rows in w.sections[start:]:
            body += [f"### {sec_title}", ""]
            if sec_desc:
                body += [_cell(sec_desc), ""]
            if sec_rows:
                body += _table(sec_rows)
            elif not sec_desc:
                body += ["(no keys of its own)", ""]
    lines = [f"# {title}", "", intro, "", "## Top level", ""] + _table(top) + body
    return "\n".join(lines).rstrip() + "\n"


def _table(rows: List[tuple]) -> List[str]:
    out = ["| key | type | default | unit | description |", "|---|---|---|---|---|"]
    out += [f"| `{p}` | {_cell(t)} | {_cell(d)} | {_cell(u)} | {_cell(s)} |"
            for p, t, d, u, s in rows]
    return out + [""]


def scenario_reference() -> str:
    """docs/reference/scenario.md."""
    schema = scenario_json_schema()
    return key_reference(
        schema, "Scenario file reference",
        "Every key of a scenario (experiment) file, generated from the package's schema "
        "(`drake-imp schema` prints it as JSON Schema; do not edit this page by hand: "
        "`make reference` writes it). A path is dotted from the top of the file; `[]` is "
        "an item of a list, `<name>` a key of your choosing (a joint, a link, a case). "
        "Units are SI. A file has a base scenario (these keys) and `cases` that override "
        "it key by key; `null` switches an optional part off.\n\n"
        "| key | type | description |\n|---|---|---|\n"
        + "".join(f"| `{k}` | {'mapping' if k == 'cases' else 'string'} | {_cell(v)} |\n"
                  for k, v in EXPERIMENT_KEYS.items() if k != "case"),
        root=schema["$defs"]["Scenario"])
