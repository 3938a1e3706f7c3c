"""The URDF text as Drake's strict parser can take it, edited in place so that every line keeps
its number (Drake's messages then name the user's own file and line).

Always (Drake could not use these parts, and they have nothing to do with control):
- collision meshes Drake cannot use for point contact (not .obj/.vtk/.gltf) are dropped
  (only for a plant with geometry);
- ``<mimic>`` tags on fixed joints are dropped (they mean nothing there; Drake refuses them).

The lenient pass (default; ``robot.urdf_strict: true`` turns it off) also mends the authoring
slips that ROS tools and most viewers accept, one notice per kind of fix naming file and line:
- a material defined again, differently: the first definition is kept (Drake's order: the
  top-level materials, then the links' in file order);
- a material used but never defined: a neutral grey;
- ``package:///x`` is read as ``package://x``;
- a mesh that cannot be found: its ``<visual>`` is dropped, and so is its ``<collision>``
  unless the scenario collides with the links (``robot.collision: links``): then it is refused;
- a robot without a name takes the file's stem;
- a ``<transmission>`` or ``<mimic>`` that names a joint not in the file is dropped;
- placeholder limits on a moving joint (lower = upper, effort 0, velocity 0: a CAD
  exporter's) are read as no limit.
"""
from __future__ import annotations

import re
import xml.parsers.expat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

#: Mesh formats Drake's point contact can use as collision geometry (convex hull).
CONTACT_MESH_FORMATS = (".obj", ".vtk", ".gltf")
#: The colour given to a material that is used but never defined.
NEUTRAL_RGBA = "0.6 0.6 0.6 1"
MOVING_JOINTS = ("revolute", "prismatic", "continuous")


class UrdfRefused(ValueError):
    """The URDF cannot be mended without changing what the scenario needs (one line)."""


@dataclass
class Element:
    tag: str
    attrs: Dict[str, str]
    begin: int                      # byte offsets [begin, stop) of the whole element
    stop: int
    line: int
    parent: Optional["Element"] = None
    children: List["Element"] = field(default_factory=list)

    def child(self, tag: str) -> Optional["Element"]:
        return next((c for c in self.children if c.tag == tag), None)


def parse_elements(data: bytes) -> Element:
    """The element tree with byte spans and lines (expat: positions in ``data`` exactly)."""
    parser = xml.parsers.expat.ParserCreate()
    stack: List[Element] = []
    root: List[Element] = []

    def start(tag, attrs):
        begin = parser.CurrentByteIndex
        el = Element(tag, attrs, begin, -1, parser.CurrentLineNumber,
                     stack[-1] if stack else None)
        if stack:
            stack[-1].children.append(el)
        else:
            root.append(el)
        tag_end = data.index(b">", begin)
        if data[tag_end - 1:tag_end] == b"/":          # <tag ... />: complete already
            el.stop = tag_end + 1
        stack.append(el)

    def end(tag):
        el = stack.pop()
        if el.stop < 0:                                # at the start of </tag>
            el.stop = data.index(b">", parser.CurrentByteIndex) + 1

    parser.StartElementHandler, parser.EndElementHandler = start, end
    parser.Parse(data, True)
    return root[0]


def walk(el: Element):
    yield el
    for c in el.children:
        yield from walk(c)


@dataclass
class Fixes:
    """Byte edits [begin, stop) -> replacement (same newline count), grouped notices."""
    path: Path
    data: bytes
    edits: List[Tuple[int, int, bytes]] = field(default_factory=list)
    removed: List[Tuple[int, int]] = field(default_factory=list)
    groups: Dict[str, List[Tuple[int, str]]] = field(default_factory=dict)   # kind -> lines

    def removed_at(self, pos: int) -> bool:
        return any(b <= pos < s for b, s in self.removed)

    def remove(self, el: Element, kind: str, what: str) -> None:
        self.removed.append((el.begin, el.stop))
        self.groups.setdefault(kind, []).append((el.line, what))

    def replace(self, begin: int, stop: int, new: bytes, line: int, kind: Optional[str],
                what: str = "") -> None:
        self.edits.append((begin, stop, new))
        if kind is not None:
            self.groups.setdefault(kind, []).append((line, what))

    def apply(self) -> bytes:
        data = self.data
        spans = [(b, s, b"") for b, s in self.removed]
        spans += [e for e in self.edits if not self.removed_at(e[0])]
        for begin, stop, new in sorted(spans, reverse=True):
            pad = data[begin:stop].count(b"\n") - new.count(b"\n")
            data = data[:begin] + new + b"\n" * max(pad, 0) + data[stop:]
        return data

    def notices(self, templates: Dict[str, Callable[[List[Tuple[int, str]]], str]]) -> List[str]:
        out = []
        for kind, items in self.groups.items():
            items = sorted(items)
            head = f"{self.path.name}:{items[0][0]}: " if kind not in GLOBAL_KINDS else ""
            more = ""
            if len(items) > 1 and kind not in GLOBAL_KINDS:
                lines = ", ".join(str(line) for line, _ in items[1:6])
                more = (f" (and {len(items) - 1} more: line{'s' if len(items) > 2 else ''} "
                        f"{lines}{', ...' if len(items) > 6 else ''})")
            out.append(head + templates[kind](items) + more)
        return out


#: The notices of the always-on fixes keep their earlier wording (one line, no file:line).
GLOBAL_KINDS = ("unusable_collision", "fixed_mimic")


def _subjects(items) -> str:
    return ", ".join(dict.fromkeys(w for _, w in items))


TEMPLATES: Dict[str, Callable] = {
    "unusable_collision": lambda items: (
        f"dropped {len(items)} collision mesh(es) Drake cannot use for contact (not "
        f"{'/'.join(CONTACT_MESH_FORMATS)}) on links {', '.join(sorted(set(w for _, w in items)))}"
        f"; visuals are kept"),
    "fixed_mimic": lambda items: (
        f"dropped the <mimic> tag of {len(items)} fixed joint(s) (it means nothing there): "
        f"{', '.join(w for _, w in items)}"),
    "triple_slash": lambda items: "read 'package:///' as 'package://'",
    "no_name": lambda items: f"the robot has no name: named it {items[0][1]!r} (the file's stem)",
    "material_again": lambda items: (
        f"material {_subjects(items)} defined again, differently: the first definition is "
        f"kept"),
    "material_undefined": lambda items: (
        f"material {_subjects(items)} used but never defined: a neutral grey"),
    "missing_visual": lambda items: (
        f"mesh {items[0][1]!r} not found: its <visual> dropped"),
    "missing_collision": lambda items: (
        f"mesh {items[0][1]!r} not found: its <collision> dropped (the links do not collide "
        f"in this scenario)"),
    "dangling_transmission": lambda items: (
        f"<transmission> of joint {_subjects(items)}, which is not in the file: dropped"),
    "dangling_mimic": lambda items: (
        f"<mimic> of joint {_subjects(items)}, which is not in the file: dropped (the joint "
        f"moves on its own)"),
    "placeholder_limits": lambda items: (
        f"joint {_subjects(items)}: placeholder limits (lower = upper, effort 0, velocity 0) "
        f"read as no limit"),
}


def _mesh_file(uri: str, base_dir: Path, package_path: Callable[[str], Optional[str]]
               ) -> Optional[Path]:
    """The file a mesh URI names (Drake's rules), or None when it cannot be resolved."""
    if uri.startswith("package://"):
        name, _, rest = uri[len("package://"):].partition("/")
        root = package_path(name)
        return Path(root, rest) if root else None
    if uri.startswith("file://"):
        return Path(uri[len("file://"):])
    p = Path(uri)
    return p if p.is_absolute() else base_dir / p


def _material_key(el: Element):
    """(rgba, texture) of a material definition, None for a bare reference."""
    color, texture = el.child("color"), el.child("texture")
    rgba = None
    if color is not None and color.attrs.get("rgba", "").strip():
        try:
            rgba = tuple(float(v) for v in color.attrs["rgba"].split())
        except ValueError:
            rgba = color.attrs["rgba"]
    tex = texture.attrs.get("filename") or None if texture is not None else None
    return None if rgba is None and tex is None else (rgba, tex)


def prepare_urdf(text: str, path: Path, package_path: Callable[[str], Optional[str]],
                 geometry: bool, strict: bool = False,
                 link_collision: bool = False) -> Tuple[str, List[str]]:
    """The text as Drake can take it and a notice per kind of fix (see the module docstring);
    the text itself when nothing changes. ``geometry``: the plant has a SceneGraph (collision
    meshes matter); ``link_collision``: the scenario needs the links' collision geometry.
    Raises UrdfRefused (one line, file:line) or ValueError for XML that is not well formed."""
    data = text.encode()
    try:
        root = parse_elements(data)
    except Exception as e:  # noqa: BLE001 - expat's error: not well-formed XML
        raise ValueError(str(e)) from None
    fx = Fixes(path, data)
    elements = list(walk(root))
    joints = {el.attrs.get("name") for el in elements if el.tag == "joint"
              and el.parent is root}

    def mesh_uri(el: Element) -> Optional[str]:
        mesh = el.child("geometry").child("mesh") if el.child("geometry") else None
        if mesh is None:
            return None
        uri = mesh.attrs.get("filename", "")
        return uri.replace("package:///", "package://", 1) if not strict else uri

    # Always: unusable collision meshes (with geometry), mimic tags on fixed joints.
    for el in elements:
        if el.tag == "collision" and el.parent is not None and el.parent.tag == "link" \
                and geometry:
            uri = mesh_uri(el)
            if uri is not None and Path(uri).suffix.lower() not in CONTACT_MESH_FORMATS:
                fx.remove(el, "unusable_collision", el.parent.attrs.get("name", "?"))
        if el.tag == "mimic" and el.parent is not None and el.parent.tag == "joint" \
                and el.parent.attrs.get("type") == "fixed":
            fx.remove(el, "fixed_mimic", el.parent.attrs.get("name", "?"))
    if not strict:
        _lenient(root, elements, joints, fx, path, package_path, geometry, link_collision,
                 mesh_uri)
    if not fx.removed and not fx.edits:
        return text, []
    out = fx.apply().decode()
    base_dir = path.parent

    def absolute(match):
        fn = match.group(2)         # parsed from a string: a file needs a file:// URI
        if "://" in fn:
            return match.group(0)
        return f'{match.group(1)}file://{(base_dir / fn).resolve()}"'
    out = re.sub(r'(<(?:mesh|texture)\b[^>]*?\bfilename\s*=\s*")([^"]*)"', absolute, out)
    return out, fx.notices(TEMPLATES)


def _lenient(root, elements, joints, fx: Fixes, path, package_path, geometry,
             link_collision, mesh_uri) -> None:
    data_name = path.stem
    if root.tag == "robot" and not root.attrs.get("name", "").strip():
        begin = root.begin
        fx.replace(begin, begin + len("<robot"), f'<robot name="{data_name}"'.encode(),
                   root.line, "no_name", data_name)
    # Meshes that cannot be found.
    for el in elements:
        if el.tag not in ("visual", "collision") or el.parent is None \
                or el.parent.tag != "link" or fx.removed_at(el.begin):
            continue
        uri = mesh_uri(el)
        if uri is None:
            continue
        f = _mesh_file(uri, path.parent, package_path)
        if f is not None and f.is_file():
            continue
        if el.tag == "visual":
            fx.remove(el, "missing_visual", uri)
        elif link_collision and geometry:
            raise UrdfRefused(f"{path}:{el.line}: collision mesh {uri!r} of link "
                              f"{el.parent.attrs.get('name', '?')!r} not found, and "
                              f"robot.collision: links needs it (fix the path, or use "
                              f"robot.collision: tool)")
        else:
            fx.remove(el, "missing_collision", uri)
    # Transmissions and mimics naming a joint that is not in the file.
    for el in elements:
        if el.tag == "transmission" and el.parent is root:
            names = [j.attrs.get("name") for j in el.children if j.tag == "joint"]
            missing = [n for n in names if n not in joints]
            if missing:
                fx.remove(el, "dangling_transmission", missing[0])
        if el.tag == "mimic" and el.parent is not None and el.parent.tag == "joint" \
                and el.attrs.get("joint") not in joints and not fx.removed_at(el.begin):
            fx.remove(el, "dangling_mimic", el.attrs.get("joint", "?"))
    # Placeholder limits on a moving joint.
    for el in elements:
        if el.tag == "limit" and el.parent is not None and el.parent.tag == "joint" \
                and el.parent.attrs.get("type") in MOVING_JOINTS:
            a = el.attrs
            try:
                placeholder = (float(a["lower"]) == float(a["upper"])
                               and float(a.get("effort", "nan")) == 0.0
                               and float(a.get("velocity", "nan")) == 0.0)
            except (KeyError, ValueError):
                placeholder = False
            if placeholder:
                fx.replace(el.begin, el.stop, b"<limit/>", el.line, "placeholder_limits",
                           el.parent.attrs.get("name", "?"))
    # package:/// read as package:// (where the element is kept).
    for el in elements:
        uri = el.attrs.get("filename", "")
        if uri.startswith("package:///") and not fx.removed_at(el.begin):
            at = fx.data.index(b"package:///", el.begin, el.stop)
            fx.replace(at, at + len("package:///"), b"package://", el.line, "triple_slash")
    _materials(root, elements, fx)


def _materials(root: Element, elements: List[Element], fx: Fixes) -> None:
    """Drake's material rules, met: the first definition of a name holds (a later different
    one becomes a reference to it), a reference needs a definition before it (a neutral grey
    where there is none, the dropped definition's colour where its visual was dropped)."""
    def used(el: Element) -> bool:        # a nameless material is the visual's own
        return el.tag == "material" and el.parent is not None and bool(
            el.attrs.get("name", "").strip()) and (
            el.parent is root or el.parent.tag in ("visual", "collision"))
    order = [el for el in root.children if used(el)]
    order += [el for el in elements if used(el) and el.parent is not root]
    defined: Dict[str, tuple] = {}
    dropped: Dict[str, Element] = {}
    for el in order:
        name, key = el.attrs.get("name", ""), _material_key(el)
        if fx.removed_at(el.begin):
            if key is not None:
                dropped.setdefault(name, el)
            continue
        if key is not None:
            if name in defined and defined[name] != key:
                fx.replace(el.begin, el.stop, f'<material name="{name}"/>'.encode(), el.line,
                           "material_again", repr(name))
            defined.setdefault(name, key)
        elif name not in defined:
            if name in dropped:         # the definition went with a dropped visual: move it
                source = dropped[name]
                new = b" ".join(fx.data[source.begin:source.stop].split())
                fx.replace(el.begin, el.stop, new, el.line, None)
                defined[name] = _material_key(source)
            else:
                fx.replace(el.begin, el.stop, f'<material name="{name}"><color rgba='
                           f'"{NEUTRAL_RGBA}"/></material>'.encode(), el.line,
                           "material_undefined", repr(name))
                defined[name] = ((0.0,), None)
