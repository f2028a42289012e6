"""Mass and inertia tensor from a component list (paper section 3, corrected).

Each component has a mass, a shape with dimensions, and a position of its
centre in the body frame (FRD, m). The tensor about the centre of mass is the
sum of each shape's own tensor plus the parallel-axis term
m (|r|^2 E - r r^T). Shape formulas (docs/model.md lists the paper's slips):
  point: 0
  rod of length L along unit d: m L^2 / 12 (E - d d^T)
  cylinder radius r, height h, axis d: m r^2 / 2 about d, m (3 r^2 + h^2) / 12 across
  box with edges (a, b, c) along x, y, z: m/12 diag(b^2+c^2, a^2+c^2, a^2+b^2)
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import Table, load_toml
from ..errors import UserError

SHAPES = ("point", "rod", "cylinder", "box")


@dataclass(frozen=True)
class Component:
    name: str
    mass_kg: float
    shape: str
    position_frd_m: tuple[float, float, float]
    length_m: float = 0.0
    radius_m: float = 0.0
    height_m: float = 0.0
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_frd: tuple[float, float, float] = (0.0, 0.0, 1.0)


def own_inertia(c: Component) -> np.ndarray:
    """Inertia of one component about its own centre, body axes (kg m^2, 3x3)."""
    d = np.asarray(c.axis_frd, float)
    d = d / np.linalg.norm(d)
    dd, eye = np.outer(d, d), np.eye(3)
    m = c.mass_kg
    if c.shape == "point":
        return np.zeros((3, 3))
    if c.shape == "rod":
        return m * c.length_m**2 / 12.0 * (eye - dd)
    if c.shape == "cylinder":
        r, h = c.radius_m, c.height_m
        return m * (3 * r * r + h * h) / 12.0 * (eye - dd) + m * r * r / 2.0 * dd
    a, b, cc = c.size_m
    return m / 12.0 * np.diag([b * b + cc * cc, a * a + cc * cc, a * a + b * b])


def inertia_tensor(components: list[Component]) -> tuple[float, np.ndarray, np.ndarray]:
    """Total mass (kg), centre of mass (FRD, m) and inertia about it (kg m^2)."""
    m = sum(c.mass_kg for c in components)
    if m <= 0:
        raise UserError("total component mass must be > 0")
    com = sum(c.mass_kg * np.asarray(c.position_frd_m) for c in components) / m
    inertia = np.zeros((3, 3))
    for c in components:
        r = np.asarray(c.position_frd_m) - com
        inertia += own_inertia(c) + c.mass_kg * (r @ r * np.eye(3) - np.outer(r, r))
    return m, com, inertia


def _component(t: Table) -> Component:
    shape = t.str("shape", choices=SHAPES)
    kw = dict(name=t.str("name"), mass_kg=t.num("mass_kg", positive=True), shape=shape,
              position_frd_m=t.vec("position_frd_m", 3))
    if shape == "rod":
        kw["length_m"] = t.num("length_m", positive=True)
    if shape == "cylinder":
        kw["radius_m"] = t.num("radius_m", positive=True)
        kw["height_m"] = t.num("height_m", min=0.0)
    if shape == "box":
        size = t.vec("size_m", 3)
        if min(size) <= 0:
            raise t.fail("size_m", f"edges must be > 0, got {list(size)}")
        kw["size_m"] = size
    if shape in ("rod", "cylinder"):
        axis = t.vec("axis_frd", 3, default=(0.0, 0.0, 1.0) if shape == "cylinder" else ...)
        if np.linalg.norm(axis) == 0:
            raise t.fail("axis_frd", "must not be the zero vector")
        kw["axis_frd"] = axis
    t.done()
    return Component(**kw)


@dataclass(frozen=True)
class ComponentsFile:
    weighed_mass_kg: float | None
    reference_inertia_kg_m2: tuple[float, float, float] | None
    reference_label: str
    unaccounted_assumption: str
    components: tuple[Component, ...]


def load_components(path: Path) -> ComponentsFile:
    """Read a components TOML (see data/examples/paper-table1.toml)."""
    path = Path(path)
    t = Table(load_toml(path), path)
    comps = tuple(_component(c) for c in t.subs("component"))
    if not comps:
        raise t.fail("component", "at least one component is needed")
    weighed = t.num("weighed_mass_kg", None, positive=True) if t.has("weighed_mass_kg") else None
    ref = t.vec("reference_inertia_kg_m2", 3) if t.has("reference_inertia_kg_m2") else None
    label = t.str("reference_label", "reference")
    assumption = t.str("unaccounted_mass", "centre", choices=("centre", "scaled"))
    t.done()
    return ComponentsFile(weighed, ref, label, assumption, comps)


def analyse(cf: ComponentsFile) -> dict:
    """Inertia results, checks and warnings as a plain dict (JSON-ready)."""
    m, com, inertia = inertia_tensor(list(cf.components))
    warnings: list[str] = []
    total = m
    unaccounted = 0.0
    if cf.weighed_mass_kg is not None:
        unaccounted = cf.weighed_mass_kg - m
        if unaccounted < -1e-9:
            warnings.append(f"components weigh {m:.3f} kg, more than the weighed "
                            f"{cf.weighed_mass_kg:.3f} kg")
        elif unaccounted > 1e-9:
            if cf.unaccounted_assumption == "centre":
                how = "assumed a point mass at the centre of mass (adds no inertia)"
            else:
                how = "assumed spread like the listed components (inertia scaled by mass)"
                inertia = inertia * (cf.weighed_mass_kg / m)
            warnings.append(f"{unaccounted:.3f} kg of the weighed {cf.weighed_mass_kg:.3f} kg "
                            f"is not in the component list: {how}")
        total = cf.weighed_mass_kg
    eig = np.linalg.eigvalsh(inertia)
    ixx, iyy, izz = np.diag(inertia)
    checks = {
        "positive_definite": bool(eig.min() > 0),
        "triangle_inequality": bool(ixx + iyy >= izz and iyy + izz >= ixx and ixx + izz >= iyy),
        "flat_izz_over_ixx_plus_iyy": float(izz / (ixx + iyy)),
    }
    if not checks["positive_definite"]:
        warnings.append("inertia is not positive definite")
    if not checks["triangle_inequality"]:
        warnings.append("inertia breaks the triangle inequality")
    if abs(checks["flat_izz_over_ixx_plus_iyy"] - 1) > 0.2:
        warnings.append("Izz differs from Ixx + Iyy by more than 20 %: not a flat airframe?")
    out = {
        "component_mass_kg": m, "mass_kg": total, "unaccounted_mass_kg": unaccounted,
        "centre_of_mass_frd_m": com.tolist(), "inertia_kg_m2": inertia.tolist(),
        "checks": checks, "warnings": warnings,
    }
    if cf.reference_inertia_kg_m2 is not None:
        out["reference"] = {"label": cf.reference_label,
                            "diag_kg_m2": list(cf.reference_inertia_kg_m2)}
        if abs(cf.reference_inertia_kg_m2[2] / (ixx + iyy) - 1) > 0.2:
            warnings.append(f"{cf.reference_label} Izz {cf.reference_inertia_kg_m2[2]:.6f} is far "
                            f"from Ixx + Iyy = {ixx + iyy:.6f} expected for a flat X airframe")
    return out
