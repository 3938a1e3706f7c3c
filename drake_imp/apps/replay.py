"""Diagram drawing (Drake's GetGraphvizString + the ``dot`` program) and Meshcat replay."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path
from typing import Optional

from drake_imp.results.files import atomic_write_bytes
from drake_imp.sim.schema import Scenario


class GraphvizMissing(RuntimeError):
    """The ``dot`` program (Debian package graphviz) is not installed."""


def diagram_dot(s: Scenario, max_depth: int = 2, implementation: Optional[str] = None) -> str:
    """The scenario's closed-loop Diagram as graphviz text (Drake's own rendering); depth 2
    draws the controller as one box with its blocks inside (with ``implementation``
    "fused": the one FusedController)."""
    from drake_imp.sim.diagram import build_diagram
    return build_diagram(s, implementation=implementation).diagram.GetGraphvizString(
        max_depth=max_depth)


class GraphvizFailed(RuntimeError):
    """The ``dot`` program is there but failed (plugins not configured, ...)."""


def render_dot(dot_text: str, fmt: str = "svg") -> bytes:
    """Run graphviz ``dot`` on the text; raise GraphvizMissing if it is not installed,
    GraphvizFailed (one line) if it fails."""
    exe = shutil.which("dot")
    if exe is None:
        raise GraphvizMissing("the graphviz 'dot' program is not installed "
                              "(apt-get install graphviz)")
    try:
        proc = subprocess.run([exe, f"-T{fmt}"], input=dot_text.encode(), capture_output=True,
                              check=False, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as e:
        raise GraphvizFailed(f"graphviz 'dot' ({exe}) could not run: {e}") from None
    if proc.returncode != 0 or not proc.stdout:
        err = " ".join(proc.stderr.decode(errors="replace").split())[:200]
        raise GraphvizFailed(f"graphviz 'dot' ({exe}) failed with exit status "
                             f"{proc.returncode}{': ' + err if err else ''}")
    return proc.stdout


def write_diagram_files(s: Scenario, out_dir: Path) -> Optional[str]:
    """Write diagram.dot and, when graphviz works, diagram.svg. Returns None when both were
    written, else why diagram.svg was skipped (one line)."""
    text = diagram_dot(s)
    atomic_write_bytes(out_dir / "diagram.dot", text.encode())
    try:
        svg = render_dot(text, "svg")
    except (GraphvizMissing, GraphvizFailed) as e:
        return str(e)
    atomic_write_bytes(out_dir / "diagram.svg", svg)
    return None


# --------------------------------------------------------------------------- Meshcat replay
_AXIS = {"x": 0, "y": 1, "z": 2}


class MeshcatUnavailable(RuntimeError):
    """No Meshcat server could be started (every port of its range busy, ...)."""


#: Where Meshcat listens unless the user opens it with --meshcat-host (Drake's own default,
#: "*", is every interface: anyone on the network could move the live session's sliders).
LOCAL_HOST = "localhost"


def make_meshcat(host: str = LOCAL_HOST, say=None):
    """A Meshcat server bound to ``host`` (localhost by default). Another host (``*``: every
    interface) is said in one line through ``say``. Raises MeshcatUnavailable."""
    from pydrake.geometry import Meshcat, MeshcatParams
    try:
        meshcat = Meshcat(MeshcatParams(host=host))
    except RuntimeError as e:
        raise MeshcatUnavailable(" ".join(str(e).split())[:200]) from None
    if host not in (LOCAL_HOST, "127.0.0.1", "::1") and say is not None:
        say(f"meshcat: listening on {host}:{meshcat.port()}, open to the network (anyone "
            f"who reaches it can open the page and use its controls)")
    return meshcat


def visualizer_add_on(meshcat, publish_period: float = 1.0 / 60.0):
    """An add-on for build_diagram / run_case: Drake's MeshcatVisualizer on the plant's
    illustration geometry, as the system ``meshcat_visualizer``."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

    def add(builder, plant, scene_graph, systems=None):
        params = MeshcatVisualizerParams(publish_period=publish_period)
        vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
        vis.set_name("meshcat_visualizer")
        return {"meshcat_visualizer": vis}
    return add


def set_camera(meshcat, task_axes, hand) -> None:
    """A spatial arm: look at the hand from the front-side; a planar arm in the x-y plane:
    look down on it from +z."""
    import numpy as np
    if "z" in task_axes:
        target = np.asarray(hand, dtype=float).copy()
        target[2] *= 0.6
        meshcat.SetCameraPose(target + np.array([1.1, -0.9, 0.5]), target)
    else:
        meshcat.SetCameraPose(np.array([0.0, -0.5, 11.0]), np.array([0.0, 0.0, 0.0]))


def save_replay(meshcat, result, path: Path, task_axes=("x", "y")) -> Path:
    """Draw the reference path (and its final point as a green ball) and the end-effector
    trace, then write Meshcat's self-contained static HTML (the recorded animation)."""
    import numpy as np
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform

    def to_3d(xy):
        pts = np.zeros((3, len(xy)))
        for j, axis in enumerate(task_axes):
            if axis in _AXIS:                   # rotation axes are not drawn as paths
                pts[_AXIS[axis]] = xy[:, j]
        return np.asfortranarray(pts[:, ::10])

    set_camera(meshcat, task_axes, to_3d(result["x"]).mean(axis=1))
    meshcat.SetLine("/drake_imp/reference", to_3d(result["xd"]), 2.0, Rgba(0.1, 0.1, 0.1, 1))
    goal = to_3d(result["xd"][-1:])[:, 0]
    meshcat.SetObject("/drake_imp/goal", Sphere(0.1 if "z" not in task_axes else 0.015),
                      Rgba(0.1, 0.7, 0.2, 1))
    meshcat.SetTransform("/drake_imp/goal", RigidTransform(goal))
    meshcat.SetLine("/drake_imp/end_effector", to_3d(result["x"]), 2.0, Rgba(0.1, 0.4, 0.9, 1))
    return atomic_write_bytes(path, meshcat.StaticHtml().encode())
