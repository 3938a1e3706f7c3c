"""The study file's schema: pydantic dataclasses of its keys, for its JSON Schema and key
reference (``drake-imp schema --study``). ``sweep.load_study`` checks a file by hand against
the same keys (and resolves its key paths against the scenario schema, which no JSON Schema
can); a test holds the two together.
"""

from dataclasses import field
from typing import Annotated, Any, Dict, List, Optional, Union

from pydantic import Field, StrictBool, StrictInt, StrictStr

from drake_imp.sim.schema import Float, Positive, schema
from drake_imp.studies.sweep import DISTRIBUTIONS

Pair = Annotated[List[Float], Field(min_length=2, max_length=2)]


@schema
class Uniform:
    uniform: Pair
    """[lo, hi]: uniform on [lo, hi) (lo < hi)."""


@schema
class Normal:
    normal: Pair
    """[mean, std]: normal (std >= 0)."""


@schema
class LogUniform:
    loguniform: Pair
    """[lo, hi]: log-uniform on [lo, hi) (0 < lo < hi)."""


@schema
class Choice:
    choice: Annotated[List[Any], Field(min_length=1)]
    """[a, b, ...]: one of the values, each as likely."""


assert set(DISTRIBUTIONS) == {"uniform", "normal", "loguniform", "choice"}
Distribution = Union[Uniform, Normal, LogUniform, Choice]


@schema
class RandomConfig:
    """Monte Carlo: ``samples`` draws of every parameter, reproducible from ``seed``; each
    draw is one point (times the grid's points when both are given)."""
    samples: Annotated[StrictInt, Field(ge=1)]
    """How many draws."""
    parameters: Annotated[Dict[str, Distribution], Field(min_length=1)]
    """A distribution per dotted key path of the scenario (``controller.model.mass_scale:
    {uniform: [0.8, 1.2]}``)."""
    seed: StrictInt = 0
    """The seed of the draws."""


@schema
class StudyFile:
    """A study: a scenario, the cases to run, and the points (a grid and/or random draws over
    dotted key paths of the scenario). Every (point, case) is one run, compared with the
    baseline case of the same point."""
    scenario: StrictStr
    """The scenario file, relative to this file."""
    name: Optional[StrictStr] = None
    """The study's name (its results folder); default the file's name without .yaml."""
    cases: Optional[List[StrictStr]] = None
    """The cases to run (the scenario's baseline is added); default every case."""
    duration: Optional[Positive] = None
    """[s] Every run's duration, instead of the scenario's."""
    grid: Dict[str, Annotated[List[Any], Field(min_length=1)]] = field(default_factory=dict)
    """Full factorial: a non-empty list of values per dotted key path of the scenario
    (``robot.driver.command_delay: [0, 1, 2]``)."""
    random: Optional[RandomConfig] = None
    """Random draws (Monte Carlo), below."""
    fixed_baseline: StrictBool = False
    """true: the points leave the baseline case as the scenario has it (one baseline for
    every point); false: the baseline runs at every point too."""


def study_json_schema() -> Dict[str, Any]:
    """The JSON Schema of a study file."""
    from drake_imp.sim.schema_doc import DRAFT, _model_schema
    out = _model_schema(StudyFile)
    return {"$schema": DRAFT, "title": "drake-imp study",
            **{k: v for k, v in out.items() if k != "title"}}


def study_reference() -> str:
    """docs/reference/study.md."""
    from drake_imp.sim.schema_doc import key_reference
    return key_reference(
        study_json_schema(), "Study file reference",
        "Every key of a study file (`drake-imp sweep STUDY`), generated from the package's "
        "schema (`drake-imp schema --study`; `make reference` writes this page). A key path "
        "(in `grid` and `random.parameters`) is any dotted path of the scenario reference, "
        "e.g. `controller.ismc.d_max`.")
