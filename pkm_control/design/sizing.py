"""Step 6 of the section 3.2 procedure: a design sized for a target work area.

:func:`design_for_area` runs steps 1-5 at L = 1 (synthesis, workspace,
inscribed rectangle, envelope) and scales every length by
sqrt(target_area / S), as the paper's Table 2 scales Table 1 to 1 m^2.
Plain numpy, no ROS; lengths in m, areas in m^2.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
import pickle
import tempfile
from pathlib import Path
from typing import NamedTuple

from pkm_control.design.bounds import DesignError, check_bounds
from pkm_control.design.rectangles import Rectangle, best_rectangle, verified_work_area
from pkm_control.design.synthesis import Binding, Synthesis, synthesize
from pkm_control.design.workspace import Envelope, envelope, singularity_margins
from pkm_control.kinematics import Geometry, GeometryError, WorkArea

__all__ = ['DesignResult', 'design_for_area', 'CACHE_DIR_VARIABLE', 'cache_dir']

# Synthesising a design takes about a second of CPU, and every node of a
# node set starts from one (each process anew): the L = 1 design is kept on
# disk, keyed by its arguments and by the source of the code that computes
# it, so that a change of either computes it again.  This variable names
# the folder; set to '' it turns the disk cache off.
CACHE_DIR_VARIABLE = 'PKM_CONTROL_CACHE_DIR'
# The modules whose source the cached designs depend on.
_DESIGN_SOURCES = ('design', 'kinematics.py')


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """A machine dimensioned for a target work area.

    :param geometry: Dimensions (m), scaled so that the work area has ``target_area``.
    :param work_area: The inscribed rectangle as the controller's work area,
        shrunk by :data:`WORK_AREA_SHRINK` and verified inside.
    :param rectangle: The inscribed rectangle before that shrink (m).
    :param envelope: Bounding box of the mechanism (m).
    :param l0_binding: Where L0 meets its bound (joints in m).
    :param drho_binding: Where Drho meets its bound (joints in m).
    :param unit_geometry: The same machine at L = 1 (Table 1).
    :param unit_area: S / L^2 (Table 1's last row).
    :param unit_envelope: Envelope surface / L^2.
    :param target_area: The prescribed work area (m^2).
    :param shape: 'rectangle' or 'square'.
    :param lambda_min: Lower velocity amplification bound kept everywhere.
    :param lambda_max: Upper velocity amplification bound kept everywhere.
    :param parallel_distance_min: Smallest |det A| / L^2 over the joint box.
    :param serial_distance_min: Smallest min |B_ii| / L over the joint box.
    """

    geometry: Geometry
    work_area: WorkArea
    rectangle: Rectangle
    envelope: Envelope
    l0_binding: Binding
    drho_binding: Binding
    unit_geometry: Geometry
    unit_area: float
    unit_envelope: float
    target_area: float
    shape: str
    lambda_min: float
    lambda_max: float
    parallel_distance_min: float
    serial_distance_min: float

    @property
    def scale(self) -> float:
        """Strut length L (m): the factor from the L = 1 machine to this one."""
        return self.geometry.strut_length

    def to_dict(self) -> dict:
        """Plain data for JSON output: angles (rad and deg), lengths (m), areas (m^2)."""
        g, u = self.geometry, self.unit_geometry
        return {
            'alpha1': g.alpha1, 'alpha2': g.alpha2,
            'alpha1_deg': math.degrees(g.alpha1), 'alpha2_deg': math.degrees(g.alpha2),
            'working_mode': list(g.working_mode), 'assembly_mode': g.assembly_mode,
            'lambda_min': self.lambda_min, 'lambda_max': self.lambda_max,
            'shape': self.shape, 'target_area': self.target_area,
            'table1': {'L0_per_L': u.base_length, 'Drho_per_L': u.joint_range,
                       'S_per_L2': self.unit_area, 'envelope_per_L2': self.unit_envelope},
            'L0': g.base_length, 'L': g.strut_length, 'Drho': g.joint_range,
            'envelope_area': self.envelope.area,
            'envelope': self.envelope.to_dict(),
            'rectangle': self.rectangle.to_dict(),
            'work_area': {'center': list(self.work_area.center), 'angle': self.work_area.angle,
                          'width': self.work_area.width, 'height': self.work_area.height,
                          'area': self.work_area.area,
                          'origin': list(self.work_area.origin)},
            'l0_binding': self.l0_binding.to_dict(),
            'drho_binding': self.drho_binding.to_dict(),
            'parallel_distance_min': self.parallel_distance_min,
            'serial_distance_min': self.serial_distance_min,
        }


class _UnitDesign(NamedTuple):
    synthesis: Synthesis
    rectangle: Rectangle
    envelope: Envelope
    parallel_distance_min: float
    serial_distance_min: float


def cache_dir():
    """The folder of the disk cache (a Path), or None when it is off (CACHE_DIR_VARIABLE)."""
    folder = os.environ.get(CACHE_DIR_VARIABLE)
    if folder is None:
        base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'),
                                                                 '.cache')
        folder = os.path.join(base, 'pkm_control')
    return Path(folder) if folder else None


@functools.lru_cache(maxsize=1)
def _source_digest() -> str:
    """SHA-256 of the design code's source (the files of _DESIGN_SOURCES)."""
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for name in _DESIGN_SOURCES:
        path = package / name
        for source in sorted(path.glob('*.py')) if path.is_dir() else [path]:
            digest.update(source.name.encode())
            digest.update(source.read_bytes())
    return digest.hexdigest()


def _cache_file(key: tuple):
    folder = cache_dir()
    if folder is None:
        return None
    name = hashlib.sha256(repr((key, _source_digest())).encode()).hexdigest()[:32]
    return folder / f'unit_design_{name}.pickle'


def _load(path, key):
    try:
        with open(path, 'rb') as handle:
            stored_key, value = pickle.load(handle)
    except Exception:  # absent, unreadable or from another version: computed again
        return None
    return value if stored_key == (key, _source_digest()) and isinstance(
        value, _UnitDesign) else None


def _store(path, key, value) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # Written aside and renamed: nodes starting together never read half a file.
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False) as handle:
            pickle.dump(((key, _source_digest()), value), handle)
        os.replace(handle.name, path)
    except (OSError, pickle.PicklingError):
        pass  # a read-only home: computed each time, as without the cache


@functools.lru_cache(maxsize=256)
def _unit_design(alpha1, alpha2, lambda_min, lambda_max, working_mode, assembly_mode, shape):
    """The design at L = 1, independent of the target area (from the disk cache if there)."""
    key = (alpha1, alpha2, lambda_min, lambda_max, working_mode, assembly_mode, shape)
    path = _cache_file(key)
    found = None if path is None else _load(path, key)
    if found is None:
        found = _compute_unit_design(*key)
        if path is not None:
            _store(path, key, found)
    return found


def _compute_unit_design(alpha1, alpha2, lambda_min, lambda_max, working_mode, assembly_mode,
                         shape):
    synthesis = synthesize(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                           assembly_mode, 1.0, shape)
    unit = synthesis.geometry
    rect = best_rectangle(unit, square=shape == 'square')
    parallel, serial = singularity_margins(unit)
    return _UnitDesign(synthesis, rect, envelope(unit), parallel, serial)


@functools.lru_cache(maxsize=256)
def _design_cached(alpha1, alpha2, target_area, lambda_min, lambda_max, working_mode,
                   assembly_mode, shape):
    unit_design = _unit_design(alpha1, alpha2, lambda_min, lambda_max, working_mode,
                               assembly_mode, shape)
    synthesis, rect = unit_design.synthesis, unit_design.rectangle
    unit = synthesis.geometry
    scale = math.sqrt(target_area / rect.area)
    geom = unit.scaled(scale)
    rect_scaled = rect.scaled(scale)
    return DesignResult(
        geometry=geom,
        work_area=verified_work_area(geom, rect_scaled, lambda_min, lambda_max),
        rectangle=rect_scaled,
        envelope=unit_design.envelope.scaled(scale),
        l0_binding=synthesis.l0_binding.scaled(scale),
        drho_binding=synthesis.drho_binding.scaled(scale),
        unit_geometry=unit,
        unit_area=rect.area,
        unit_envelope=unit_design.envelope.area,
        target_area=target_area,
        shape=shape,
        lambda_min=lambda_min,
        lambda_max=lambda_max,
        parallel_distance_min=unit_design.parallel_distance_min,
        serial_distance_min=unit_design.serial_distance_min)


def design_for_area(alpha1, alpha2, target_area=1.0, lambda_min=1.0 / 3.0, lambda_max=3.0,
                    working_mode=(1, 1), assembly_mode=1, shape='rectangle') -> DesignResult:
    """The section 3.2 procedure, scaled so that the work area has ``target_area``.

    :param alpha1: Rail 1 direction (rad).
    :param alpha2: Rail 2 direction (rad).
    :param target_area: Prescribed work-area surface (m^2), > 0.
    :param lambda_min: Lower velocity amplification bound, in (0, 1).
    :param lambda_max: Upper velocity amplification bound, > 1.
    :param working_mode: (w1, w2), each +1 or -1.
    :param assembly_mode: +1 or -1.
    :param shape: 'rectangle' (largest rectangle, best orientation) or
        'square' (largest square, best orientation).
    :return: A :class:`DesignResult`; cached per argument tuple.
    :raises DesignError: for bad inputs or when no design exists.
    """
    if shape not in ('rectangle', 'square'):
        raise DesignError(f"shape must be 'rectangle' or 'square', got {shape!r}")
    try:
        target_area = float(target_area)
    except (TypeError, ValueError):
        raise DesignError(f'target_area must be a number, got {target_area!r}') from None
    if not (math.isfinite(target_area) and target_area > 0.0):
        raise DesignError(f'target_area must be > 0 m^2, got {target_area!r}')
    check_bounds(float(lambda_min), float(lambda_max))
    modes = tuple(int(m) for m in working_mode)
    try:
        Geometry(alpha1, alpha2, 1.0, 1.0, 1.0, modes, assembly_mode)
    except GeometryError as error:
        raise DesignError(str(error)) from None
    return _design_cached(float(alpha1), float(alpha2), target_area, float(lambda_min),
                          float(lambda_max), modes, int(assembly_mode), shape)
