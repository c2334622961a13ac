"""The DHC-6 Twin Otter's whole-aircraft definition, read from JSBSim's own model file.

JSBSim (LGPL) ships ``aircraft/DHC6/DHC6.xml`` (E. Hofman, built from the UIUC Smart Icing Systems
Twin Otter data; docs/MODEL.md "The whole aircraft").  This module reads that file from the
installed ``jsbsim`` package at run time — it copies none of it — and returns a
:class:`DHC6Definition` in SI units: the geometry, the mass properties, the surfaces' travel, the
engines' positions and every aerodynamic term as JSBSim names it (``aero/coefficient/CLalpha``
...), with its table.

The force and moment model that evaluates those terms (:mod:`otter_gym.sixdof.aerodynamics`) is
written out term by term, so the terms it expects are listed here (:data:`EXPECTED_TERMS`): a
file whose functions differ (a term added, a table over another variable) is refused with a
``ValueError`` naming the term, rather than evaluated wrongly.

Frames: JSBSim's *structural* frame (x aft, y right, z up; inches in the file, metres here) for
locations, and body axes (x forward, y right, z down) about the centre of gravity for the inertia
tensor, as JSBSim's ``FGMassBalance`` forms it.
"""

from __future__ import annotations

import functools
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..units import FT, INCH, LBM, SLUG_FT2

__all__ = ["AXES", "EXPECTED_TERMS", "DHC6Definition", "Table", "Term", "jsbsim_aircraft_file", "load_dhc6"]

AXES = ("DRAG", "SIDE", "LIFT", "ROLL", "PITCH", "YAW")
"""JSBSim's aerodynamic axes: three wind-axis forces, then three body-axis moments."""

# The reference quantities JSBSim multiplies each coefficient by (dimensional in the file: qbar·S is a
# force, qbar·S·b a moment): every term of the DHC-6 starts with qbar·S, the moments with b or c too.
_REFERENCE = {"aero/qbar-psf", "metrics/Sw-sqft", "metrics/bw-ft", "metrics/cbarw-ft"}

EXPECTED_TERMS: dict[str, tuple[str, tuple[str, ...], tuple[str, ...]]] = {
    # name: (axis, the product's other properties, the table's independent variables (row, column, table))
    "aero/coefficient/CD0": ("DRAG", (), ("aero/alpha-rad",)),
    "aero/coefficient/CDi": ("DRAG", ("aero/cl-squared",), ()),
    "aero/coefficient/CDmach": ("DRAG", (), ("velocities/mach",)),
    "aero/coefficient/CDflap": ("DRAG", ("fcs/flap-pos-norm",), ()),
    "aero/coefficient/CDsb": ("DRAG", ("fcs/speedbrake-pos-norm",), ()),
    "aero/coefficient/CDbeta": ("DRAG", (), ("aero/mag-beta-rad",)),
    "aero/coefficient/CDde": ("DRAG", ("fcs/mag-elevator-pos-rad",), ()),
    "aero/coefficient/CYb": ("SIDE", ("aero/beta-rad",), ()),
    "aero/coefficient/CYdr": ("SIDE", ("fcs/rudder-pos-rad",), ()),
    "aero/coefficient/CYp": ("SIDE", ("aero/bi2vel", "velocities/p-aero-rad_sec"), ()),
    "aero/coefficient/CYr": ("SIDE", ("aero/bi2vel", "velocities/r-aero-rad_sec"), ()),
    "aero/coefficient/CLalpha": ("LIFT", (), ("aero/alpha-rad",)),
    "aero/coefficient/dCLflap": ("LIFT", (), ("fcs/flap-pos-deg",)),
    "aero/coefficient/dCLsb": ("LIFT", ("fcs/speedbrake-pos-norm",), ()),
    "aero/coefficient/CLde": ("LIFT", ("fcs/elevator-pos-rad",), ()),
    "aero/coefficient/CLq": ("LIFT", ("velocities/q-aero-rad_sec", "aero/ci2vel"), ()),
    "aero/coefficient/Clb": ("ROLL", (), ("aero/beta-rad", "aero/alpha-rad")),
    "aero/coefficient/Clp": ("ROLL", ("aero/bi2vel", "velocities/p-aero-rad_sec"), ()),
    "aero/coefficient/Clr": ("ROLL", ("aero/bi2vel", "velocities/r-aero-rad_sec"), ()),
    "aero/coefficient/Clda": ("ROLL", ("fcs/left-aileron-pos-rad",), ("velocities/mach",)),
    "aero/coefficient/Cldr": ("ROLL", ("fcs/rudder-pos-rad",), ()),
    "aero/coefficient/Cma": ("PITCH", (), ("aero/alpha-rad",)),
    "aero/coefficient/CmDe": ("PITCH", (), ("aero/alpha-rad", "fcs/elevator-pos-rad", "fcs/flap-pos-deg")),
    "aero/coefficient/CmT": ("PITCH", ("systems/propulsion/thrust-coefficient",), ("aero/alpha-rad",
                                                                                   "fcs/flap-pos-deg")),
    "aero/coefficient/Cmq": ("PITCH", ("aero/ci2vel", "velocities/q-aero-rad_sec"), ()),
    "aero/coefficient/Cmadot": ("PITCH", ("aero/ci2vel", "aero/alphadot-rad_sec"), ()),
    "aero/coefficient/Cnb": ("YAW", ("aero/beta-rad",), ("aero/alpha-rad", "fcs/flap-pos-deg")),
    "aero/coefficient/Cnr": ("YAW", ("aero/bi2vel", "velocities/r-aero-rad_sec"), ()),
    "aero/coefficient/Cnp": ("YAW", ("aero/bi2vel", "velocities/p-aero-rad_sec"), ()),
    "aero/coefficient/Cndr": ("YAW", ("fcs/rudder-pos-rad",), ()),
    "aero/coefficient/Cnda": ("YAW", ("fcs/left-aileron-pos-rad",), ()),
}  # fmt: skip
"""Every aerodynamic term of JSBSim's DHC-6 that :mod:`otter_gym.sixdof.aerodynamics` evaluates."""


@dataclass(frozen=True)
class Table:
    """One of JSBSim's tables (``FGTable``): linear in each variable, held at its end values outside.

    ``data`` has one axis per variable, in the order of ``variables`` (JSBSim's row, column, table).
    """

    variables: tuple[str, ...]
    """JSBSim's names of the independent variables (their units are in the names: ``-rad``, ``-deg``)."""
    breakpoints: tuple[np.ndarray, ...]
    """Each variable's breakpoints, increasing."""
    data: np.ndarray

    def __call__(self, *keys: float) -> float:
        """The table's value at ``keys`` (one per variable), as ``FGTable::GetValue`` gives it."""
        if len(keys) != len(self.variables):
            raise ValueError(f"a table of {self.variables} takes {len(self.variables)} keys, got {len(keys)}")
        values = self.data
        for bp, key in zip(reversed(self.breakpoints), reversed(keys)):  # the last axis first
            values = np.apply_along_axis(lambda y, bp=bp, key=key: np.interp(key, bp, y), -1, values)
        return float(values)


@dataclass(frozen=True)
class Term:
    """One aerodynamic function of the file: ``qbar·S·[b or c]·value·Π properties·table(...)``."""

    name: str
    axis: str
    value: float
    """The product's constant (1 if it has none)."""
    properties: tuple[str, ...]
    """The product's properties other than the reference quantities (qbar, S, b, c)."""
    table: Table | None


@dataclass(frozen=True)
class DHC6Definition:
    """The DHC-6 of JSBSim's model file, in SI units (see the module docstring for the frames)."""

    path: str
    """The file read."""
    wing_area_m2: float
    span_m: float
    chord_m: float
    aero_reference_m: np.ndarray
    """The aerodynamic reference point (structural frame)."""
    mass_kg: float
    """Empty weight, the point mass and the fuel (JSBSim's initial contents; burn is not modelled)."""
    cg_m: np.ndarray
    """The centre of gravity (structural frame)."""
    inertia_kgm2: np.ndarray
    """The inertia tensor about the CG in body axes (3×3, symmetric; off-diagonal = −products)."""
    elevator_range_rad: tuple[float, float]
    aileron_range_rad: tuple[float, float]
    """Each aileron's travel (down positive), as JSBSim's ``Left Aileron Control`` and ``Right ...``."""
    rudder_range_rad: tuple[float, float]
    flap_max_deg: float
    """The flap deflection JSBSim's ``Flap Normalization`` maps to ``fcs/flap-pos-norm`` = 1."""
    engine_positions_m: np.ndarray
    """(2, 3): the left and the right propeller (structural frame); thrust along body x."""
    terms: dict[str, Term] = field(repr=False)
    """Every aerodynamic term by its JSBSim name (:data:`EXPECTED_TERMS`)."""

    def structural_to_body(self, r_m: np.ndarray) -> np.ndarray:
        """A location (structural frame) as a vector from the CG in body axes (``StructuralToBody``)."""
        d = np.asarray(r_m, dtype=np.float64) - self.cg_m
        return np.array([-d[0], d[1], -d[2]])

    def table(self, name: str) -> Table:
        """The table of the term ``name`` (e.g. ``"aero/coefficient/CLalpha"``)."""
        term = self.terms[name]
        if term.table is None:
            raise KeyError(f"the term {name!r} has no table")
        return term.table


def per_definition(make):
    """``make(d)`` computed once per definition object ``d`` and then shared: the packed tables the compiled
    code reads (and never writes) of a definition."""
    cache: dict[int, tuple[DHC6Definition, object]] = {}

    def get(d: DHC6Definition):
        hit = cache.get(id(d))
        if hit is None or hit[0] is not d:  # (an id is reused once its object is gone; the object is kept)
            hit = cache[id(d)] = (d, make(d))
        return hit[1]

    return get


def jsbsim_aircraft_file(name: str = "DHC6") -> Path:
    """The model file ``aircraft/<name>/<name>.xml`` of the installed ``jsbsim`` package.

    Raises ``ImportError`` with the install command when ``jsbsim`` is missing.
    """
    try:
        import jsbsim
    except ImportError as exc:  # pragma: no cover - the test extra installs it
        raise ImportError("the whole-aircraft model reads JSBSim's DHC-6 definition: pip install jsbsim "
                          "(or otter-gym[sixdof])") from exc  # fmt: skip
    path = Path(jsbsim.get_default_root_dir()) / "aircraft" / name / f"{name}.xml"
    if not path.is_file():
        raise FileNotFoundError(f"jsbsim {jsbsim.__version__} has no aircraft file {path}")
    return path


def _number(el: ET.Element | None, what: str, unit: str | None = None) -> float:
    """The element's number; with ``unit``, a ``unit=`` attribute other than it is refused (the caller converts
    from that unit: a file that changed it would otherwise be misread)."""
    if el is None or el.text is None:
        raise ValueError(f"the DHC-6 definition has no {what}")
    check_unit(el, what, unit)
    return float(el.text)


def check_unit(el: ET.Element, what: str, unit: str | None) -> None:
    """Refuse ``el`` if its ``unit=`` attribute names another unit than ``unit`` (JSBSim's spelling)."""
    given = el.get("unit")
    if unit is not None and given is not None and given.strip().upper() != unit:
        raise ValueError(f"the DHC-6 definition gives {what} in {given}; this model reads it in {unit}")


def _location_m(el: ET.Element | None, what: str) -> np.ndarray:
    if el is None:
        raise ValueError(f"the DHC-6 definition has no location of {what}")
    scale = {"IN": INCH, "FT": FT, "M": 1.0}[el.get("unit", "IN").upper()]
    return np.array([_number(el.find(k), f"{what} {k}") for k in ("x", "y", "z")]) * scale


def _table(el: ET.Element) -> Table:
    """``FGTable``'s layouts: a column of (key, value) pairs; a matrix with the column keys on its first line;
    several matrices, one per ``breakPoint`` of a third variable."""
    variables = tuple(v.text.strip() for v in el.findall("independentVar"))
    blocks = el.findall("tableData")
    matrices = [np.array([[float(x) for x in line.split()] for line in b.text.strip().splitlines()], dtype=object)
                for b in blocks]  # fmt: skip
    if len(variables) == 1:
        m = np.array(matrices[0].tolist(), dtype=np.float64)
        return Table(variables, (m[:, 0].copy(),), m[:, 1].copy())
    grids = []
    for m in matrices:
        cols = np.array(m[0], dtype=np.float64)
        body = np.array(m[1:].tolist(), dtype=np.float64)
        grids.append((body[:, 0].copy(), cols, body[:, 1:].copy()))
    rows, cols = grids[0][0], grids[0][1]
    if len(variables) == 2:
        return Table(variables, (rows, cols), grids[0][2])
    if any(not (np.array_equal(g[0], rows) and np.array_equal(g[1], cols)) for g in grids):
        raise ValueError("a three-variable table whose matrices have different breakpoints")  # pragma: no cover
    planes = np.array([float(b.get("breakPoint")) for b in blocks])
    return Table(variables, (rows, cols, planes), np.stack([g[2] for g in grids], axis=-1))


def _term(fn: ET.Element, axis: str) -> Term:
    name = fn.get("name", "")
    product = fn.find("product")
    if product is None or len(fn) - (fn.find("description") is not None) != 1:
        raise ValueError(f"the DHC-6 term {name!r} is not a single product (this model evaluates products only)")
    props, value, table = [], 1.0, None
    for child in product:
        if child.tag == "property":
            p = child.text.strip()
            if p not in _REFERENCE:
                props.append(p)
        elif child.tag == "value":
            value *= float(child.text)
        elif child.tag == "table":
            if table is not None:
                raise ValueError(f"the DHC-6 term {name!r} has two tables")
            table = _table(child)
        else:
            raise ValueError(f"the DHC-6 term {name!r} has a <{child.tag}>, which this model does not evaluate")
    return Term(name, axis, value, tuple(props), table)


def _check_terms(terms: dict[str, Term], path: str) -> None:
    missing = sorted(set(EXPECTED_TERMS) - set(terms))
    extra = sorted(set(terms) - set(EXPECTED_TERMS))
    if missing or extra:
        raise ValueError(f"{path}: its aerodynamic terms differ from the ones this model evaluates "
                         f"(missing: {missing}, not evaluated: {extra})")  # fmt: skip
    for name, (axis, props, variables) in EXPECTED_TERMS.items():
        t = terms[name]
        got = (t.axis, t.properties, t.table.variables if t.table is not None else ())
        if got != (axis, props, variables):
            raise ValueError(f"{path}: the term {name} is {got}, this model evaluates {(axis, props, variables)}")


def _systems(root: ET.Element, path: str) -> list[ET.Element]:
    """The aircraft file and the system files it names (JSBSim looks for them in ``Systems/`` beside it)."""
    here = Path(path).parent / "Systems"
    return [root] + [ET.parse(here / el.get("file")).getroot() for el in root.findall("system") if el.get("file")]


def _surface_range(roots: list[ET.Element], component: str) -> tuple[float, float]:
    for el in (e for r in roots for e in r.iter("aerosurface_scale")):
        if el.get("name") == component:
            r = el.find("range")
            return _number(r.find("min"), f"{component} min"), _number(r.find("max"), f"{component} max")
    raise ValueError(f"the DHC-6 definition has no flight-control component {component!r}")


def _flap_max_deg(roots: list[ET.Element]) -> float:
    for el in (e for r in roots for e in r.iter("aerosurface_scale")):
        if el.get("name") == "Flap Normalization":
            d, r = el.find("domain"), el.find("range")
            if _number(d.find("min"), "flap min") != 0.0 or _number(r.find("min"), "flap norm min") != 0.0 or \
                    _number(r.find("max"), "flap norm max") != 1.0:
                raise ValueError("the DHC-6's flap normalisation is not [0, max] -> [0, 1]")
            return _number(d.find("max"), "flap max")
    raise ValueError("the DHC-6 definition has no flight-control component 'Flap Normalization'")


def _inertia(mb: ET.Element, masses: list[tuple[float, np.ndarray]], cg: np.ndarray) -> np.ndarray:
    """``FGMassBalance``: the file's inertia (about the empty CG) plus, for the empty aircraft and each point
    mass, its parallel-axis term about the loaded CG, in body axes (kg, m)."""

    def moment(key: str) -> float:
        el = mb.find(key)
        return 0.0 if el is None else _number(el, key, "SLUG*FT2") * SLUG_FT2

    ixx, iyy, izz, ixy, ixz, iyz = (moment(k) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
    if mb.get("negated_crossproduct_inertia", "true") == "false":
        j = np.array([[ixx, ixy, -ixz], [ixy, iyy, iyz], [-ixz, iyz, izz]])
    else:
        j = np.array([[ixx, -ixy, ixz], [-ixy, iyy, -iyz], [ixz, -iyz, izz]])
    for m, r in masses:
        d = r - cg
        v = np.array([-d[0], d[1], -d[2]])
        j += m * (np.dot(v, v) * np.eye(3) - np.outer(v, v))
    return j


@functools.cache
def _load(path: str, mtime: float) -> DHC6Definition:
    root = ET.parse(path).getroot()
    metrics = root.find("metrics")
    wing_area = _number(metrics.find("wingarea"), "wing area", "FT2") * FT * FT
    span = _number(metrics.find("wingspan"), "wing span", "FT") * FT
    chord = _number(metrics.find("chord"), "chord", "FT") * FT
    aero_rp = next(_location_m(el, "AERORP") for el in metrics.findall("location") if el.get("name") == "AERORP")
    mb = root.find("mass_balance")
    empty = (_number(mb.find("emptywt"), "empty weight", "LBS") * LBM,
             next(_location_m(el, "CG") for el in mb.findall("location") if el.get("name") == "CG"))  # fmt: skip
    masses = [empty]
    for pm in mb.findall("pointmass"):
        masses.append((_number(pm.find("weight"), "point mass weight", "LBS") * LBM, _location_m(pm.find("location"),
                                                                                           "point mass")))  # fmt: skip
    prop = root.find("propulsion")
    for tank in prop.findall("tank"):
        masses.append((_number(tank.find("contents"), "tank contents", "LBS") * LBM, _location_m(tank.find("location"),
                                                                                           "tank")))  # fmt: skip
    mass = sum(m for m, _ in masses)
    cg = sum(m * r for m, r in masses) / mass
    engines = np.array([_location_m(e.find("thruster/location"), "thruster") for e in prop.findall("engine")])
    for e in prop.findall("engine"):
        orient = e.find("thruster/orient")
        if orient is not None and any(_number(orient.find(k), k) != 0.0 for k in ("roll", "pitch", "yaw")):
            raise ValueError(f"{path}: a thruster is not aligned with body x, which this model assumes")
    terms: dict[str, Term] = {}
    for axis_el in root.find("aerodynamics").findall("axis"):
        axis = axis_el.get("name")
        if axis not in AXES:
            raise ValueError(f"{path}: an aerodynamic axis {axis!r}; this model reads {AXES}")
        for fn in axis_el.findall("function"):
            t = _term(fn, axis)
            terms[t.name] = t
    _check_terms(terms, path)
    systems = _systems(root, path)
    left = _surface_range(systems, "Left Aileron Control")
    if _surface_range(systems, "Right Aileron Control") != left:
        raise ValueError(f"{path}: the ailerons' travels differ, which this model assumes they do not")
    return DHC6Definition(
        path=path, wing_area_m2=wing_area, span_m=span, chord_m=chord, aero_reference_m=aero_rp, mass_kg=mass,
        cg_m=cg, inertia_kgm2=_inertia(mb, masses, cg), elevator_range_rad=_surface_range(systems, "Elevator Control"),
        aileron_range_rad=left, rudder_range_rad=_surface_range(systems, "Rudder Control"),
        flap_max_deg=_flap_max_deg(systems), engine_positions_m=engines,
        terms=terms)  # fmt: skip


def load_dhc6(path: str | os.PathLike | None = None) -> DHC6Definition:
    """The DHC-6 definition of JSBSim's model file (by default the installed ``jsbsim`` package's).

    Args:
        path: a ``DHC6.xml`` to read instead of the installed one.

    Returns:
        The definition in SI units (read once per file and kept).

    Example:
        >>> from otter_gym.sixdof import load_dhc6
        >>> d = load_dhc6()
        >>> round(d.mass_kg)  # empty weight, pilot and fuel
        4588
        >>> d.table("aero/coefficient/CLalpha")(0.0)  # the lift coefficient at α = 0
        0.44
    """
    p = Path(path) if path is not None else jsbsim_aircraft_file()
    if not p.is_file():
        raise FileNotFoundError(f"no DHC-6 definition at {p}")
    return _load(str(p.resolve()), p.stat().st_mtime)
