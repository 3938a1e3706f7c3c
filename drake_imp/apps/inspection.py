"""Describe a Diagram from Drake's own API: systems, ports, state, periodic events, wiring."""
from __future__ import annotations

from typing import Any, Dict, List, Optional

from pydrake.systems.framework import Diagram, PortDataType


def _ports(ports) -> List[Dict[str, Any]]:
    """name, kind and size (None for abstract-valued ports) of each port."""
    out = []
    for p in ports:
        vector = p.get_data_type() == PortDataType.kVectorValued
        out.append({"name": p.get_name(), "kind": "vector" if vector else "abstract",
                    "size": int(p.size()) if vector else None})
    return out


def describe_diagram(diagram: Diagram,
                     publish_periods: Optional[Dict[str, float]] = None,
                     max_depth: int = 2) -> Dict[str, Any]:
    """Every subsystem with its input/output ports (name, size), state sizes, periodic discrete
    update (Drake's GetUniquePeriodicDiscreteUpdateAttribute), and the diagram's connections
    (Diagram.connection_map). Subsystems that are Diagrams themselves (the controller) are
    listed too, up to ``max_depth`` levels, named by path (``controller/dob``), with their
    internal connections. ``publish_periods``: periodic publish events known to the builder
    (the loggers), by system name; Drake's Python API does not list them."""
    publish_periods = publish_periods or {}
    systems: List[Dict[str, Any]] = []
    connections: List[Dict[str, str]] = []
    _describe_level(diagram, "", max_depth, publish_periods, systems, connections)
    connections.sort(key=lambda c: (c["from"], c["to"]))
    return {"name": diagram.get_name(), "systems": systems, "connections": connections}


def _describe_level(diagram: Diagram, prefix: str, depth: int, publish_periods,
                    systems: List[Dict[str, Any]], connections: List[Dict[str, str]]) -> None:
    for sys in diagram.GetSystems():
        ctx = sys.CreateDefaultContext()
        discrete = [int(ctx.get_discrete_state(i).size())
                    for i in range(ctx.num_discrete_state_groups())]
        events = []
        attr = sys.GetUniquePeriodicDiscreteUpdateAttribute()
        if attr is not None:
            events.append({"type": "discrete_update", "period_s": attr.period_sec(),
                           "offset_s": attr.offset_sec()})
        if sys.get_name() in publish_periods:
            events.append({"type": "publish", "period_s": publish_periods[sys.get_name()],
                           "offset_s": 0.0})
        systems.append({
            "name": prefix + sys.get_name(),
            "type": type(sys).__name__,
            "inputs": _ports(sys.get_input_port(i) for i in range(sys.num_input_ports())),
            "outputs": _ports(sys.get_output_port(i) for i in range(sys.num_output_ports())),
            "continuous_states": int(ctx.num_continuous_states()),
            "discrete_state_groups": discrete,
            "abstract_states": int(ctx.num_abstract_states()),
            "periodic_events": events,
        })
        if isinstance(sys, Diagram) and depth > 1:
            _describe_level(sys, f"{prefix}{sys.get_name()}/", depth - 1, publish_periods,
                            systems, connections)
    for (dst, in_index), (src, out_index) in diagram.connection_map().items():
        connections.append({
            "from": f"{prefix}{src.get_name()}.{src.get_output_port(out_index).get_name()}",
            "to": f"{prefix}{dst.get_name()}.{dst.get_input_port(in_index).get_name()}",
        })


def format_description(d: Dict[str, Any]) -> str:
    """Human-readable text of describe_diagram's result."""
    lines = [f"Diagram {d['name']!r}: {len(d['systems'])} systems, "
             f"{len(d['connections'])} connections", ""]
    for s in d["systems"]:
        state = []
        if s["continuous_states"]:
            state.append(f"continuous {s['continuous_states']}")
        if s["discrete_state_groups"]:
            state.append("discrete " + "+".join(map(str, s["discrete_state_groups"])))
        if s["abstract_states"]:
            state.append(f"abstract {s['abstract_states']}")
        lines.append(f"{s['name']}  [{s['type']}]  state: {', '.join(state) or 'none'}")
        for e in s["periodic_events"]:
            lines.append(f"    event  periodic {e['type']} every {e['period_s'] * 1e3:g} ms "
                         f"(offset {e['offset_s'] * 1e3:g} ms)")
        for tag, ports in (("in ", s["inputs"]), ("out", s["outputs"])):
            for p in ports:
                size = p["size"] if p["size"] is not None else "abstract"
                lines.append(f"    {tag}  {p['name']:<36} {size}")
    lines += ["", "connections:"]
    lines += [f"    {c['from']}  ->  {c['to']}" for c in d["connections"]]
    return "\n".join(lines)
