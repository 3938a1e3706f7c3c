"""A generated corpus of bad scenario files: every leaf of two scenarios that use every key
(tests/data/every_key_*.yaml), mutated to NaN, inf, a word, a wrong-length list and an
unknown key beside it. Each mutation must be refused at load with one line (ScenarioError,
no other exception), except the few that the docs call meaningful (MEANINGFUL below)."""
import copy
import math
import re

import pytest
import yaml
from conftest import REPO

from drake_imp.sim.robot import example_robot_data_root
from drake_imp.sim.scenario import ScenarioError, load_experiment

DATA = REPO / "tests/data"
WRONG_LENGTH = 5        # no per-joint (7, 8), per-axis (1-3, 6) or 3-vector list has 5

#: (generic key path, mutation) pairs that are meaningful, as documented:
MEANINGFUL = {
    ("name", "word"),                               # any experiment name
    ("environment[].name", "word"),                 # any object name
    ("disturbance[].stop", "inf"),                  # a term that never stops
    ("command_fault.stop", "inf"),                  # a fault that never stops
    ("robot.packages", "unknown_key"),              # any package name (its folder exists)
}


def leaves(data, path=""):
    """(path, value) of every scalar and every list of scalars in ``data``, depth first."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from leaves(value, f"{path}.{key}" if path else str(key))
    elif isinstance(data, list) and data and all(isinstance(v, dict) for v in data):
        for i, value in enumerate(data):
            yield from leaves(value, f"{path}[{i}]")
    else:
        yield path, data
        if isinstance(data, list):
            for i, value in enumerate(data):
                yield f"{path}[{i}]", value


def _steps(path):
    return [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", path)]


def mutate(data, path, kind):
    """A deep copy of ``data`` with the leaf at ``path`` mutated (None: not applicable)."""
    out = copy.deepcopy(data)
    *parents, last = _steps(path)
    holder = out
    for step in parents:
        holder = holder[step]
    value = holder[last]
    if kind == "nan":
        new = math.nan
    elif kind == "inf":
        new = math.inf
    elif kind == "word":
        new = "abc"
    elif kind == "wrong_length":
        if isinstance(value, list) and len(value) == WRONG_LENGTH:
            return None
        item = value[0] if isinstance(value, list) and value else value
        new = [item] * WRONG_LENGTH
    else:                           # unknown_key: beside the leaf, in its mapping
        if not isinstance(holder, dict):
            return None
        holder["bogus_key"] = copy.deepcopy(value)
        return out
    holder[last] = new
    return out


def generic(path: str) -> str:
    path = re.sub(r"\[\d+\]", "[]", path)
    return re.sub(r"^cases\.[^.]+\.", "", path)


def meaningful(path: str, kind: str) -> bool:
    g = generic(path)
    parent = g.rsplit(".", 1)[0] if "." in g else ""
    if kind == "unknown_key":
        return (parent, kind) in MEANINGFUL
    return (g, kind) in MEANINGFUL or (re.sub(r"\[\]$", "", g), kind) in MEANINGFUL


BASES = ["every_key_planar.yaml", "every_key_panda.yaml"]
KINDS = ["nan", "inf", "word", "wrong_length", "unknown_key"]


def corpus(name):
    data = yaml.safe_load((DATA / name).read_text())
    seen = set()
    for path, _ in leaves(data):
        for kind in KINDS:
            mutated = mutate(data, path, kind)
            if mutated is None:
                continue
            text = yaml.safe_dump(mutated, sort_keys=False)
            if text in seen:
                continue
            seen.add(text)
            yield path, kind, text


@pytest.mark.slow
@pytest.mark.parametrize("name", BASES)
def test_every_mutation_is_refused_with_one_line_unless_meaningful(name):
    if "panda" in name and example_robot_data_root() is None:
        pytest.skip("example-robot-data is not installed")
    load_experiment(DATA / name)                        # the base itself is valid
    accepted, wrong, count = [], [], 0
    for path, kind, text in corpus(name):
        count += 1
        try:
            load_experiment(text=text, base_dir=DATA, label=name)
        except ScenarioError as e:
            msg = str(e)
            if "\n" in msg or not msg.startswith(f"{name}: "):
                wrong.append((path, kind, msg))
            continue
        except Exception as e:  # noqa: BLE001 - anything else is a failure of the test
            wrong.append((path, kind, f"{type(e).__name__}: {e}"))
            continue
        if not meaningful(path, kind):
            accepted.append((path, kind))
    assert count > 300
    assert not wrong, wrong[:5]
    assert not accepted, f"{len(accepted)} of {count} accepted: {accepted[:10]}"


def test_the_meaningful_mutations_really_load():
    """The documented exceptions are accepted (so the list above is not stale)."""
    data = yaml.safe_load((DATA / "every_key_planar.yaml").read_text())
    for path, kind in [("name", "word"), ("disturbance[2].stop", "inf"),
                       ("robot.packages.drake_imp_models", "unknown_key")]:
        load_experiment(text=yaml.safe_dump(mutate(data, path, kind)), base_dir=DATA)


def test_the_issue_examples_are_refused_naming_the_key():
    base = "duration: 0.2\n"
    for text, key in [
        ("robot: {locked_joints: {joint8: .nan}}", "robot.locked_joints.joint8: must be finite"),
        ("robot: {tool: {radius: .inf}}", "robot.tool.radius: must be finite"),
        ("environment: [{shape: box, size: [.nan, 1, 1]}]", "environment[0].size[0]: must be"),
        ("robot: {tool: {}}\nenvironment: [{shape: box, size: [1, 1, 1], contact: "
         "{stiffness: .inf}}]", "environment[0].contact.stiffness: must be finite"),
        ("environment: [{}]", "environment[0]: a box needs size"),
        ("disturbance: {type: step}", "disturbance: a step needs value"),
        ("reference: {type: setpoint, position: [0, 0], amplitude: [1, 1]}",
         "reference.amplitude: does not apply to a setpoint"),
    ]:
        with pytest.raises(ScenarioError) as info:
            load_experiment(text=base + text + "\n")
        assert key in str(info.value), (text, str(info.value))
