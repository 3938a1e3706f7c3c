"""The generated reference: the JSON Schemas the package ships, the key reference and the CLI
reference are up to date with the code; every field has a description; every shipped file
validates against the schema and names it on its first line; every key of every shipped file
is in the reference; broken copies that the loader refuses, the schema refuses too."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
import yaml

from drake_imp.sim.scenario import ScenarioError, _Loader, load_experiment
from drake_imp.sim.schema_doc import _Walker, scenario_json_schema, shipped_schema_path
from drake_imp.studies.schema import study_json_schema
from drake_imp.studies.sweep import StudyError, load_study

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((REPO / "scenarios").glob("*.yaml")) + sorted(
    (REPO / "tests" / "data").glob("every_key_*.yaml"))
STUDIES = sorted((REPO / "studies").glob("*.yaml"))
sys.path.insert(0, str(REPO / "tools"))
from generate_reference import generated  # noqa: E402


@pytest.fixture(scope="module")
def scenario_schema():
    return scenario_json_schema()


@pytest.fixture(scope="module")
def validators(scenario_schema):
    return {"scenario": jsonschema.Draft202012Validator(scenario_schema),
            "study": jsonschema.Draft202012Validator(study_json_schema())}


def _read(path: Path):
    return yaml.load(path.read_text(), Loader=_Loader)


def test_generated_files_are_up_to_date():
    stale = [rel for rel, text in generated().items()
             if not (REPO / rel).is_file() or (REPO / rel).read_text() != text]
    assert not stale, f"stale (run make reference): {stale}"


def test_the_schemas_are_valid_json_schemas(scenario_schema):
    jsonschema.Draft202012Validator.check_schema(scenario_schema)
    jsonschema.Draft202012Validator.check_schema(study_json_schema())


def test_the_cli_prints_the_shipped_schemas():
    for extra, kind in (([], "scenario"), (["--study"], "study")):
        out = subprocess.run([sys.executable, "-m", "drake_imp.apps.cli", "schema", *extra],
                             capture_output=True, text=True, check=True).stdout
        assert json.loads(out) == json.loads(shipped_schema_path(kind).read_text())


@pytest.mark.parametrize("kind", ["scenario", "study"])
def test_every_field_has_a_description(kind, scenario_schema):
    schema = scenario_schema if kind == "scenario" else study_json_schema()
    missing = [f"{name}.{key}" for name, d in schema["$defs"].items()
               if not name.endswith("_partial")
               for key, prop in d.get("properties", {}).items()
               if not prop.get("description")]
    assert not missing, f"fields without a description (an attribute docstring): {missing}"


@pytest.mark.parametrize("path", SCENARIOS + STUDIES, ids=lambda p: p.name)
def test_every_shipped_file_names_its_schema_and_validates(path, validators):
    kind = "study" if path in STUDIES else "scenario"
    first = path.read_text().splitlines()[0]
    prefix = "# yaml-language-server: $schema="
    assert first.startswith(prefix), f"{path.name}: first line must be {prefix}..."
    target = (path.parent / first[len(prefix):]).resolve()
    assert target == shipped_schema_path(kind).resolve()
    errors = [f"{list(e.absolute_path)}: {e.message}"
              for e in validators[kind].iter_errors(_read(path))]
    assert not errors


def _key_paths(data, node, walker, prefix=""):
    """Each key path of ``data`` as the reference writes it (lists as [], a mapping of names
    as <name>), by walking the schema alongside the data."""
    node = walker.resolve(node)
    for member in node.get("anyOf", []) + node.get("oneOf", []):
        if isinstance(data, dict) and walker.resolve(member).get("type") == "object" or (
                isinstance(data, list) and walker.resolve(member).get("type") == "array"):
            yield from _key_paths(data, member, walker, prefix)
            return
    if "x-tagged" in node and isinstance(data, dict):
        tag = node["x-tagged"]
        name = data.get(tag["key"], tag["default"])
        yield from _key_paths(data, tag["variants"][name], walker, prefix)
        return
    if isinstance(data, list) and "items" in node:
        for item in data:
            yield from _key_paths(item, node["items"], walker, prefix + "[]")
        return
    if not isinstance(data, dict):
        return
    props = node.get("properties", {})
    values = node.get("additionalProperties")
    for key, value in data.items():
        if key in props:
            path = f"{prefix}.{key}" if prefix else key
            yield path
            yield from _key_paths(value, props[key], walker, path)
        elif isinstance(values, dict):
            yield from _key_paths(value, values, walker, f"{prefix}.<name>")


def _documented(text: str, path: str, aliases) -> bool:
    """Whether the reference has ``path``: itself, a list of one term written as the term
    (``disturbance: [...]``), or under the path whose keys it shares."""
    if f"`{path}`" in text or f"`{path.replace('[]', '', 1)}`" in text:
        return True
    return any(path.startswith(a + ".") and _documented(text, first + path[len(a):], aliases)
               for a, first in aliases.items())


def test_every_key_of_every_shipped_file_is_in_the_reference(scenario_schema):
    for kind, files, schema in (("scenario", SCENARIOS, scenario_schema),
                                ("study", STUDIES, study_json_schema())):
        text = (REPO / "docs" / "reference" / f"{kind}.md").read_text()
        walker = _Walker(schema)
        root = schema["$defs"]["Scenario"] if kind == "scenario" else schema
        walker.rows(root, "", [])
        aliases = walker.aliases
        seen = 0
        for path in files:
            data = _read(path)
            parts = [data] if kind == "study" else [
                {k: v for k, v in data.items() if k not in ("cases", "baseline")},
                *[c for c in (data.get("cases") or {}).values() if c]]
            for part in parts:
                for key in _key_paths(part, root, walker):
                    seen += 1
                    assert _documented(text, key, aliases), f"{path.name}: {key} not in " \
                        f"docs/reference/{kind}.md"
        assert seen > (400 if kind == "scenario" else 20)


# ------------------------------------------------------------ the schema refuses what the
# loader refuses: (file, a change to its data, what kind of error)
def _set(path, value):
    def change(d):
        node = d
        for k in path[:-1]:
            node = node.setdefault(k, {}) if isinstance(node, dict) else node[k]
        node[path[-1]] = value
    return change


def _drop(path):
    def change(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return change


def _cases_off(d):
    d.pop("cases", None)
    d.pop("baseline", None)


BROKEN_SCENARIOS = [
    ("paper_fig2_3.yaml", _set(["duration"], "forty"), "wrong type"),
    ("paper_fig2_3.yaml", _set(["duration"], -1.0), "out of range"),
    ("paper_fig2_3.yaml", _set(["bogus"], 1), "unknown key"),
    ("paper_fig2_3.yaml", _set(["controller", "ismc", "dmax"], 3.0), "unknown key"),
    ("paper_fig2_3.yaml", _set(["controller", "dob", "order"], 2.5), "wrong type"),
    ("paper_fig2_3.yaml", _set(["controller", "task_axes"], ["x", "w"]), "bad value"),
    ("paper_fig2_3.yaml", _set(["controller", "period"], "1ms"), "wrong type"),
    ("paper_fig2_3.yaml", _set(["reference", "type"], "spiral"), "unknown variant"),
    ("paper_fig2_3.yaml", _set(["reference", "position"], [1.0, 2.0]), "key of another variant"),
    ("paper_fig2_3.yaml", _set(["disturbance", "value"], 3.0), "key of another variant"),
    ("paper_fig2_3.yaml", _set(["cases", "proposed", "controller", "ismc", "gain"], 1.0),
     "unknown key in a case"),
    ("paper_fig2_3.yaml", _set(["cases", "proposed", "robot", "gravity"], [0.0, 1.0]),
     "wrong length in a case"),
    ("paper_fig4.yaml", _set(["robot", "driver", "command_delay"], 1.5), "wrong type"),
    ("paper_fig4.yaml", _set(["robot", "driver", "rate_limiter"], "kuka"), "bad value"),
    ("contact_wall.yaml", _set(["environment", 0, "shape"], "cone"), "unknown variant"),
    ("contact_wall.yaml", _set(["environment", 0, "contact", "model"], "soft"),
     "unknown variant"),
    ("paper_fig4.yaml", lambda d: (_cases_off(d), _drop(["reference", "position"])(d)),
     "missing required key"),
    ("paper_fig2_3.yaml", lambda d: (_cases_off(d), d.update(
        disturbance={"type": "pulse", "value": 1.0})), "missing required key"),
    ("panda_circle.yaml", lambda d: (_cases_off(d), d["robot"].update(payload={"mass": 1.0})),
     "missing required key"),
    ("paper_fig2_3.yaml", lambda d: (_cases_off(d), d["controller"].update(
        collision={"observer_gain": 100.0})), "missing required key"),
    ("paper_fig2_3.yaml", _set(["simulator_config", "integration_scheme"], "euler2"),
     "bad value"),
    ("paper_fig2_3.yaml", _set(["plant_config", "time_step"], "1e-3 s"), "wrong type"),
]


@pytest.mark.parametrize("name,change,why", BROKEN_SCENARIOS,
                         ids=[f"{n}-{w}-{i}" for i, (n, _, w) in enumerate(BROKEN_SCENARIOS)])
def test_a_broken_scenario_is_refused_by_the_loader_and_the_schema(name, change, why,
                                                                   validators):
    path = REPO / "scenarios" / name
    data = copy.deepcopy(_read(path))
    change(data)
    assert list(validators["scenario"].iter_errors(data)), f"the schema accepts it ({why})"
    with pytest.raises(ScenarioError):
        load_experiment(text=yaml.safe_dump(data), base_dir=path.parent, check_loop=False)


BROKEN_STUDIES = [
    (_drop(["scenario"]), "missing required key"),
    (_set(["bogus"], 1), "unknown key"),
    (_set(["duration"], "long"), "wrong type"),
    (_set(["grid", "controller.ismc.d_max"], []), "empty list"),
    (_set(["random"], {"seed": 1, "parameters": {"disturbance.amplitude":
                                                 {"uniform": [1.0, 2.0]}}}),
     "missing required key"),
    (_set(["random"], {"samples": 2, "parameters": {"disturbance.amplitude":
                                                    {"uniform": [1.0]}}}), "bad value"),
    (_set(["random"], {"samples": 2, "parameters": {"disturbance.amplitude":
                                                    {"beta": [1.0, 2.0]}}}), "unknown kind"),
    (_set(["fixed_baseline"], "yes"), "wrong type"),
]


@pytest.mark.parametrize("change,why", BROKEN_STUDIES,
                         ids=[f"{w}-{i}" for i, (_, w) in enumerate(BROKEN_STUDIES)])
def test_a_broken_study_is_refused_by_the_loader_and_the_schema(change, why, validators,
                                                                tmp_path):
    data = _read(REPO / "studies" / "dmax_vs_dob_tau.yaml")
    data["scenario"] = str(REPO / "scenarios" / "paper_fig2_3.yaml")
    change(data)
    assert list(validators["study"].iter_errors(data)), f"the schema accepts it ({why})"
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises((StudyError, ScenarioError)):
        load_study(path)


def test_a_case_may_switch_a_part_off_and_leave_required_keys_to_the_base(validators):
    data = {"reference": {"type": "setpoint", "position": [1.0, 1.0]},
            "cases": {"off": {"disturbance": None, "controller": {"dob": None}},
                      "moved": {"reference": {"position": [0.0, 0.0]}}, "same": None}}
    assert not list(validators["scenario"].iter_errors(data))
    # without cases the file is one scenario: every required key must be there
    assert list(validators["scenario"].iter_errors({"reference": {"type": "setpoint"}}))
