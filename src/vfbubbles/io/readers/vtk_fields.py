"""Which stored field of a VTK series is what the bubble model needs, and reading one.

``resolve_fields`` guesses the fields from their names (see the table in
``vfbubbles.io.readers.vtk``) unless ``field_map`` names them, picks the phase names and the rest
densities; ``read_field`` reads one field of a frame, checked for shape and finite values.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vfbubbles.core.frames import FrameError
from vfbubbles.core.phases import Phases
from vfbubbles.io.readers.text import printable_names
from vfbubbles.io.readers.vtk_files import Volume
from vfbubbles.io.readers.vtk_mesh import SourceMesh

log = logging.getLogger("vfbubbles")

GAS_NAMES = ("air", "gas", "vapour", "vapor", "steam")
LIQUID_NAMES = ("water", "liquid", "oil")
#: Keys of ``field_map`` whose field is a vector (3 components); the others are scalars.
VECTOR_KEYS = ("u_liquid", "u_gas")
#: Rest densities recorded when neither constants nor density fields give them, kg/m^3.
NOMINAL_RHO = {"rho_liquid": 1000.0, "rho_gas": 1.2}
#: How far a volume or mass fraction may stray outside [0, 1] before it is refused.
FRACTION_TOL = 1e-6

#: Reads a field of the first frame: ``(field name, what it is for) -> values`` (source cells).
FirstFrameReader = Callable[[str, str], np.ndarray]


def lookup_field(available: dict[str, int], candidates: Iterable[str], n_comp: int) -> str | None:
    """The first candidate present with ``n_comp`` components (exact name first, then any case)."""
    cands = [c for c in candidates if c]
    for c in cands:
        if available.get(c) == n_comp:
            return c
    lower: dict[str, list[str]] = {}
    for name, k in available.items():
        if k == n_comp:
            lower.setdefault(name.lower(), []).append(name)
    for c in cands:
        hit = lower.get(c.lower())
        if hit:
            return sorted(hit)[0]
    return None


def _phase_fields(available: dict[str, int]) -> dict[str, str]:
    """Phase name -> volume fraction field, from ``alpha.<phase>`` or ``<phase>.Volume Fraction``."""
    out = {}
    for name, k in available.items():
        if k != 1:
            continue
        m = re.fullmatch(r"alpha\.(.+)", name, re.I) or re.fullmatch(
            r"(.+)\.volume\s*fraction", name, re.I
        )
        if m:
            out.setdefault(m.group(1), name)
    return out


def _phase_of(name: str, kinds: str = "alpha|U|rho|thermo:rho") -> str | None:
    """The phase a field name is of (``alpha.air``, ``air.Velocity`` -> ``air``), else None."""
    m = re.fullmatch(rf"(?:{kinds})\.(.+)", name, re.I)
    if m:
        return m.group(1)
    m = re.fullmatch(r"(.+)\.(?:volume\s*fraction|velocity|density)", name, re.I)
    return m.group(1) if m else None


def available_fields(ds) -> dict[str, int]:
    """Field name -> number of components, cell data first (point data where no cell data)."""
    out: dict[str, int] = {}
    for data in (ds.cell_data, ds.point_data):
        for name in data.keys():
            if name in out or name.startswith("vtk"):
                continue
            a = np.asarray(data[name])
            out[name] = 1 if a.ndim == 1 else int(a.shape[1])
    return out


def rho_candidates(phase: str, key: str) -> list[str]:
    """The field names a density of ``phase`` is looked for under, ``key`` (``rho_gas``) last."""
    return [f"rho.{phase}", f"thermo:rho.{phase}", f"{phase}.Density", key]


@dataclass
class FieldChoice:
    """What ``resolve_fields`` decided, from the first frame.

    Attributes:
        names: The stored field of each of ``alpha_g``, ``alpha_l`` (liquid fraction),
            ``u_liquid``, ``u_gas``, ``c_g``, ``rho_gas``, ``rho_liquid``, ``solid`` (None:
            derived, constant or absent).
        gas_name: The gas phase's name.
        liquid_name: The liquid phase's name.
        rho_const: Constant densities (kg/m^3) by key ``rho_gas`` / ``rho_liquid``.
        nominal: The rest densities are the nominal ``NOMINAL_RHO`` (none known).
        phases: Liquid and gas with their rest densities.
    """

    names: dict[str, str | None]
    gas_name: str
    liquid_name: str
    rho_const: dict[str, float]
    nominal: bool
    phases: Phases


def resolve_fields(
    ds,
    field_map: dict[str, str],
    densities: dict[str, float],
    gas: str | None,
    where: str,
    read_first: FirstFrameReader,
) -> FieldChoice:
    """Which field is what, the phase names and the rest densities, from the first frame.

    Args:
        ds: The first frame's volume dataset.
        field_map: Fields named by the caller (``VTKSeries(field_map=...)``), key -> field name.
        densities: Constant densities by phase name (or ``"gas"``, ``"liquid"``), kg/m^3.
        gas: The gas phase's name when the caller gave it.
        where: The first frame, for error messages.
        read_first: Reads a field of the first frame (for mean densities).

    Raises:
        FrameError: a named field is absent or of the wrong shape, or a needed field cannot be
            found.
    """
    avail = available_fields(ds)
    listing = printable_names(sorted(avail)) or "none"
    fmap = _checked_field_map(avail, dict(field_map), where, listing)
    consts = {k.lower(): v for k, v in densities.items()}
    a_g, a_l, gas_name, liquid_name = _fractions(avail, fmap, gas, consts, read_first, where)
    names = {"alpha_g": a_g, "alpha_l": a_l}
    names |= _velocities(avail, fmap, gas_name, liquid_name, where)
    names["c_g"] = fmap.get("c_g") or lookup_field(avail, ["c_g"], 1)
    names["solid"] = fmap.get("solid")
    rho_const = _density_fields(avail, fmap, consts, names, gas_name, liquid_name)
    _check_densities_known(names, rho_const, gas_name, liquid_name, where, listing)
    for n in names.values():
        if n is not None and n not in ds.cell_data and n in ds.point_data:
            log.info("%s: field %s is point data; averaging it over the cells", where, n)
    rest, nominal = _rest_densities(names, rho_const, read_first)
    if nominal:
        log.warning("%s: phase densities unknown; nominal 1000 and 1.2 kg/m3 are recorded "
                    "(the bubble model uses c_g from the data)", where)  # fmt: skip
    try:
        phases = Phases((liquid_name, gas_name), np.array(rest), 1)
    except ValueError as e:
        raise FrameError(f"{where}: {e}") from None
    return FieldChoice(names, gas_name, liquid_name, rho_const, nominal, phases)


def _checked_field_map(
    avail: dict[str, int], fmap: dict[str, str], where: str, listing: str
) -> dict[str, str]:
    """``fmap`` with each name as stored (matched case-insensitively), each checked for shape."""
    for key, name in fmap.items():
        if name not in avail:
            hit = [a for a in avail if a.lower() == name.lower()]
            if len(hit) != 1:
                raise FrameError(f"{where}: field_map {key}={name}: no field {name!r}; fields: "
                                 f"{listing}")  # fmt: skip
            fmap[key] = hit[0]
        want = 3 if key in VECTOR_KEYS else 1
        if avail[fmap[key]] != want:
            raise FrameError(f"{where}: field_map {key}={fmap[key]}: field has "
                             f"{avail[fmap[key]]} components, expected {want}")  # fmt: skip
    return fmap


def _fractions(avail, fmap, gas, consts, read_first, where):
    """``(alpha_g field, liquid fraction field, gas name, liquid name)`` (fields may be None)."""
    phase_alpha = _phase_fields(avail)
    by_lower = {k.lower(): k for k in phase_alpha}
    a_g, gas_name = _gas_fraction(avail, fmap, gas, phase_alpha, by_lower, where)
    a_l = liquid_name = None
    others = {n: f for n, f in phase_alpha.items() if f != a_g and n != gas_name}
    if a_g is None and gas_name is None and len(phase_alpha) == 2:
        gas_name = _lighter(avail, list(phase_alpha), consts, read_first, where)
        a_g = phase_alpha[gas_name]
        others = {n: f for n, f in phase_alpha.items() if n != gas_name}
    if len(others) == 1:
        liquid_name, a_l = next(iter(others.items()))
        if a_g is None and gas_name is None and liquid_name.lower() not in LIQUID_NAMES:
            liquid_name = a_l = None  # one fraction, not a liquid's: which is it?
    if a_g is None and a_l is None:
        listing = printable_names(sorted(avail)) or "none"
        raise FrameError(f"{where}: no gas volume fraction found (tried alpha_g, alpha.air, "
                         f"alpha.gas, alpha.<phase>); fields: {listing}; name it with "
                         "field_map alpha_g=FIELD or gas=NAME")  # fmt: skip
    if a_g is None:
        gas_name = gas_name or "gas"
    if liquid_name is None:
        for name in avail:
            ph = _phase_of(name)
            if ph and ph.lower() != gas_name.lower() and ph.lower() in LIQUID_NAMES:
                liquid_name = ph
                break
        else:
            liquid_name = "liquid" if gas_name.lower() != "liquid" else "liquid phase"
    if a_l is None and a_g is not None and _phase_of(a_g, "alpha") is not None:
        a_l = f"alpha.{liquid_name}"  # written at some frames only, as OpenFOAM may
    return a_g, a_l, gas_name, liquid_name


def _gas_fraction(avail, fmap, gas, phase_alpha, by_lower, where):
    """``(alpha_g field, gas name)`` from ``field_map``, ``gas`` or the names (either may be None)."""
    if "alpha_g" in fmap:
        a_g = fmap["alpha_g"]
        return a_g, _phase_of(a_g, "alpha") or gas or "gas"
    if gas is not None:
        if gas.lower() in by_lower:
            gas_name = by_lower[gas.lower()]
            return phase_alpha[gas_name], gas_name
        if len(phase_alpha) == 1 and next(iter(by_lower)) not in GAS_NAMES:
            return None, gas  # interFoam: alpha.<liquid> only
        raise FrameError(f"{where}: gas={gas!r}: no field alpha.{gas}; phase fractions "
                         f"found: {sorted(phase_alpha.values()) or 'none'}")  # fmt: skip
    a_g = lookup_field(avail, ["alpha_g"], 1)
    if a_g is not None:
        return a_g, "gas"
    for g in GAS_NAMES:
        if g in by_lower:
            gas_name = by_lower[g]
            return phase_alpha[gas_name], gas_name
    return None, None


def _lighter(avail, names: list[str], consts: dict[str, float], read_first, where: str) -> str:
    """Of two phases, the one of lower mean density at the first frame."""
    rho = []
    for ph in names:
        if ph.lower() in consts:
            rho.append(consts[ph.lower()])
            continue
        f = lookup_field(avail, rho_candidates(ph, ""), 1)
        if f is None:
            raise FrameError(f"{where}: phases {names}: cannot tell which is the gas (no "
                             "density fields); name it with gas=NAME or field_map "
                             "alpha_g=FIELD")  # fmt: skip
        rho.append(float(np.mean(read_first(f, "density"))))
    return names[int(np.argmin(rho))]


def _velocities(avail, fmap, gas_name: str, liquid_name: str, where: str) -> dict[str, str | None]:
    """The ``u_liquid`` and ``u_gas`` fields (``u_gas`` None when it is the liquid's)."""
    vec = 3
    tried = list(dict.fromkeys([f"U.{liquid_name}", "U.water", "U.liquid",
                                f"{liquid_name}.Velocity", "U", "Velocity"]))  # fmt: skip
    u_liquid = fmap.get("u_liquid") or lookup_field(avail, tried, vec)
    if u_liquid is None:
        vectors = printable_names(sorted(n for n, k in avail.items() if k == 3)) or "none"
        raise FrameError(f"{where}: no liquid velocity found (tried {', '.join(tried)}); "
                         f"vector fields: {vectors}; name it with field_map u_liquid=FIELD")  # fmt: skip
    u_gas = fmap.get("u_gas") or lookup_field(
        avail, [f"U.{gas_name}", "U.air", "U.gas", f"{gas_name}.Velocity"], vec
    )
    return {"u_liquid": u_liquid, "u_gas": None if u_gas == u_liquid else u_gas}


def _density_fields(avail, fmap, consts, names, gas_name, liquid_name) -> dict[str, float]:
    """Set ``names["rho_gas"]``, ``names["rho_liquid"]``; return the constant densities by key."""
    rho_const: dict[str, float] = {}
    for key, ph in (("rho_gas", gas_name), ("rho_liquid", liquid_name)):
        const = consts.get(ph.lower(), consts.get(key.split("_")[1]))  # name, else gas/liquid
        names[key] = fmap.get(key)
        if names[key] is None and const is not None:
            rho_const[key] = const
        elif names[key] is None:
            names[key] = lookup_field(avail, rho_candidates(ph, key), 1)
    return rho_const


def _check_densities_known(names, rho_const, gas_name, liquid_name, where, listing) -> None:
    """The mass fraction needs either a ``c_g`` field or both phase densities."""
    missing = [k for k in ("rho_gas", "rho_liquid")
               if names[k] is None and k not in rho_const]  # fmt: skip
    if missing and names["c_g"] is None:
        tried = {k: ", ".join(rho_candidates(gas_name if k == "rho_gas" else liquid_name, k))
                 for k in missing}  # fmt: skip
        raise FrameError(
            f"{where}: the gas mass fraction needs the phase densities: no "
            + "; no ".join(f"{k} (tried {v})" for k, v in tried.items())
            + f"; fields: {listing}; name them with field_map "
            + ",".join(f"{k}=FIELD" for k in missing)
            + " or give the mass fraction with field_map c_g=FIELD, or constants with "
            f"densities={{{gas_name!r}: ..., {liquid_name!r}: ...}}"
        )


def _rest_densities(names, rho_const, read_first) -> tuple[list[float], bool]:
    """Liquid and gas rest densities (kg/m^3) and whether they are the nominal ones."""
    rest = []
    nominal = False
    for key in ("rho_liquid", "rho_gas"):
        if key in rho_const:
            rest.append(rho_const[key])
        elif names[key] is not None:
            rho = read_first(names[key], key)
            rest.append(float(np.mean(rho)))
        else:
            nominal = True
            rest.append(NOMINAL_RHO[key])
    return rest, nominal


def read_field(
    vol: Volume,
    mesh: SourceMesh,
    name: str,
    n_comp: int,
    key: str,
    at: str,
    required: bool = True,
) -> np.ndarray | None:
    """A field of a frame in source cell order, float64, checked for shape and finite values.

    Args:
        vol: The frame's volume dataset.
        mesh: The series' source mesh (point data is averaged over its cells' corners).
        name: The stored field.
        n_comp: 1 (scalar, read as (n,)) or 3 (vector, read as (n, 3)).
        key: What the field is for (``alpha_g``, ...), for error messages.
        at: Which frame, for error messages (``"at frame 2 (time 0.5)"``).
        required: Raise when the field is absent (else return None).
    """
    ds = vol.ds
    where = f"{vol.file}"
    if name in ds.cell_data:
        v = np.asarray(ds.cell_data[name], dtype=np.float64)
    elif name in ds.point_data:
        p = np.asarray(ds.point_data[name], dtype=np.float64)
        v = p[mesh.cell_corners()].mean(axis=1)
    else:
        if not required:
            return None
        raise FrameError(f"{where}: field {name} ({key}) is missing {at}; fields there: "
                         f"{printable_names(sorted(available_fields(ds))) or 'none'}")  # fmt: skip
    n = mesh.n_cells
    if v.ndim == 2 and v.shape[1] == 1 and n_comp == 1:
        v = v[:, 0]
    want = (n,) if n_comp == 1 else (n, n_comp)
    if v.shape != want:
        raise FrameError(f"{where}: field {name} ({key}) has shape {v.shape} {at}, expected "
                         f"{want} (one value per cell)")  # fmt: skip
    bad = ~np.isfinite(v)
    if bad.any():
        raise FrameError(f"{where}: field {name} has {int(bad.sum())} non-finite values {at} "
                         f"(first at cell {int(np.argwhere(bad)[0][0])})")  # fmt: skip
    return v


def check_fraction(v: np.ndarray, label: str, file: Path, at: str) -> np.ndarray:
    """``v`` clipped to [0, 1]; refused when it strays more than ``FRACTION_TOL`` outside.

    Args:
        v: Volume or mass fractions, (n,) float64.
        label: The field's name, for the error message.
        file: The frame's file, for the error message.
        at: Which frame, for the error message (``"at frame 2 (time 0.5)"``).
    """
    out = (v < -FRACTION_TOL) | (v > 1 + FRACTION_TOL)
    if out.any():
        raise FrameError(f"{file}: field {label} has {int(out.sum())} values outside [0, 1] {at} "
                         f"(range {v.min():.6g} .. {v.max():.6g}, first at cell "
                         f"{int(np.argmax(out))})")  # fmt: skip
    return np.clip(v, 0.0, 1.0)
