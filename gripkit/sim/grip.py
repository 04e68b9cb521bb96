"""One grip's mechanics: an object squeezed between a gel and a finger, and its weight shared by two grips.

Springs in series: the finger-level stiffness of the gel (scaled by the share of the pad a rigid body of the
object's shape presses) and the object's bulk stiffness give the normal force at a closure (object width minus
finger opening); past its range the gel bottoms out and stiffens. What that force leaves on the gel is elastic
contact of the two surfaces (`gripkit.sim.contact`: Hertz for curved objects, a tilted flat face on the gel layer
for blocks, rigid beans for a bag). Partial slip follows Cattaneo–Mindlin (Johnson, *Contact Mechanics*, 1985,
§7.1–7.2). The world (`gripkit.sim.world`) uses one `ContactModel` per object for both grippers.
"""

from __future__ import annotations

import math

from gripkit.drivers.agents import agent_index
from gripkit.errors import UsageError
from gripkit.sim.catalog import GelSpec, ObjectSpec, default_gel
from gripkit.sim.contact import Imprint, bag_imprint, block_imprint, cylinder_imprint

GRASP_DEPTH_MM = 10.0
"""How far the fingertips reach below the top of a block or bag: its top edge crosses the pad this high."""
DEFAULT_SPAN_FRACTION = 0.6
"""Default distance between the two grasp points, as a fraction of the object's length."""
BAG_SURFACE_RADIUS_MM = 60.0
"""Curvature of a bag's bulging face (ASSUMED): with the bag's softness it sets the patch."""
BAG_SHOULDER_MM = 1.0
"""A bag's rounded shoulder stays this far clear of the gel below its top edge."""


class ContactModel:
    """The pure contact mechanics of one object against one gel: force from closure, and its imprint."""

    def __init__(self, obj: ObjectSpec, gel: GelSpec) -> None:
        self.obj = obj
        self.gel = gel
        self.gel_stiffness_n_per_mm = gel.stiffness_n_per_mm * _pressed_fraction(obj, gel)
        k_obj, k_gel = obj.stiffness_n_per_mm, self.gel_stiffness_n_per_mm
        self._k_soft = k_obj * k_gel / (k_obj + k_gel)
        k_hard = k_gel * gel.bottom_out_factor
        self._k_bottomed = k_obj * k_hard / (k_obj + k_hard)
        self._bottom_force_n = k_gel * gel.max_indentation_mm
        self._bottom_closure_mm = gel.max_indentation_mm + self._bottom_force_n / k_obj
        self._tilt_rad = math.radians(gel.face_tilt_deg)

    def force_n(self, closure_mm: float) -> float:
        """Normal force at a closure (width minus opening), gel stiffening once it has bottomed out."""
        if closure_mm <= 0:
            return 0.0
        if closure_mm <= self._bottom_closure_mm:
            return self._k_soft * closure_mm
        return self._bottom_force_n + self._k_bottomed * (closure_mm - self._bottom_closure_mm)

    def closure_mm(self, force_n: float) -> float:
        """The closure that produces a normal force: the inverse of `force_n`."""
        if force_n <= 0:
            return 0.0
        if force_n <= self._bottom_force_n:
            return force_n / self._k_soft
        return self._bottom_closure_mm + (force_n - self._bottom_force_n) / self._k_bottomed

    def compression_mm(self, force_n: float) -> float:
        """The object's bulk compression under a normal force."""
        return max(0.0, force_n) / self.obj.stiffness_n_per_mm

    def slide_out_mm(self) -> float:
        """Slip after which the object has slid past the fingertips and this gripper no longer holds it."""
        if self.obj.shape == "cylinder":
            return self.gel.pad_height_mm / 2  # its equator, mid-pad, passes the fingertips
        return GRASP_DEPTH_MM

    def imprint(self, force_n: float, slip_mm: float) -> Imprint:
        """What a normal force leaves on the gel (`gripkit.sim.contact`), the object having slid `slip_mm`."""
        obj, gel = self.obj, self.gel
        length = min(obj.length_mm, gel.pad_length_mm)
        if obj.shape == "cylinder":
            return cylinder_imprint(
                force_n, radius_mm=_radius_mm(obj), length_mm=length, gel_mpa=gel.youngs_modulus_mpa,
                gel_thickness_mm=gel.thickness_mm, object_mpa=obj.surface_modulus_mpa,
            )
        if obj.shape == "bag":
            return bag_imprint(
                force_n, face_radius_mm=BAG_SURFACE_RADIUS_MM, bag_mpa=obj.surface_modulus_mpa,
                bean_radius_mm=obj.grain_radius_mm,
                bean_area_mm2=math.pi / 4 * obj.grain_length_mm * obj.grain_width_mm,
                gel_mpa=gel.youngs_modulus_mpa, max_patch_area_mm2=gel.pad_length_mm * gel.pad_height_mm,
            )
        top = GRASP_DEPTH_MM - slip_mm
        face_mm = min(top, gel.pad_height_mm) - max(0.0, top - obj.height_mm)
        return block_imprint(
            force_n, length_mm=length, height_mm=face_mm, tilt_rad=self._tilt_rad, gel_mpa=gel.youngs_modulus_mpa,
            gel_thickness_mm=gel.thickness_mm, object_mpa=obj.surface_modulus_mpa, object_depth_mm=obj.width_mm / 2,
        )

    def patch_mm(self, imprint: Imprint, slip_mm: float) -> tuple[float, float, float, float]:
        """(length, width, centre height) of the imprint's patch on the visible pad, clipped to it, and the
        height of the imprint's axis (see `ContactState.imprint_axis_mm`)."""
        pad_l, pad_h = self.gel.pad_length_mm, self.gel.pad_height_mm
        obj, half = self.obj, imprint.half_width_mm
        if obj.shape == "cylinder":
            axis = pad_h / 2 - slip_mm
            low, high = axis - half, axis + half
            length = min(obj.length_mm, pad_l)
        elif obj.shape == "bag":
            high = GRASP_DEPTH_MM - slip_mm - BAG_SHOULDER_MM
            low = high - min(2 * half, obj.height_mm)
            axis = high - half
            length = min(2 * half, obj.length_mm, pad_l)
        else:  # a block's band runs down from its top edge, where the tilted face touches first
            axis = high = GRASP_DEPTH_MM - slip_mm
            low = high - 2 * half
            length = min(obj.length_mm, pad_l)
        low, high = max(0.0, low), min(pad_h, high)
        if high <= low:
            return 0.0, 0.0, 0.0, axis
        return length, high - low, (low + high) / 2, axis

    def stick_fraction(self, load_ratio: float) -> float:
        """Cattaneo–Mindlin: the sticking share c/a of the contact for a tangential load at `load_ratio` of the
        static capacity; √(1 − ratio) for a line or band contact, ∛(1 − ratio) for a point contact (a bag)."""
        free = max(0.0, 1.0 - min(load_ratio, 1.0))
        return free ** (1 / 3) if self.obj.shape == "bag" else math.sqrt(free)

    def shear_mm(self, load_n: float, capacity_n: float) -> float:
        """Elastic gel shear under a tangential load: linear at first, steepening as partial slip spreads
        over the patch towards full slip (Cattaneo-Mindlin), saturating at a quarter of the gel thickness."""
        if capacity_n <= 0 or load_n <= 0:
            return 0.0
        ratio = min(load_n / capacity_n, 1.0)
        k_tangential = self.gel_stiffness_n_per_mm / 3  # shear modulus of a nearly incompressible gel
        per_face = capacity_n / 2  # the gel carries one of the two finger faces
        elastic = 1.5 * per_face / k_tangential * (1 - (1 - ratio) ** (2 / 3))
        limit = self.gel.thickness_mm / 4
        return limit * math.tanh(elastic / limit)


def _radius_mm(obj: ObjectSpec) -> float:
    return obj.curvature_radius_mm or obj.width_mm / 2  # the catalog requires a radius; hand-built specs may not


def _pressed_fraction(obj: ObjectSpec, gel: GelSpec) -> float:
    """The share of the visible pad a rigid body of this shape presses at half the gel's range, which scales
    the finger-level gel stiffness of the grip mechanics (a bed of springs). Fixed per object, and computed
    as when the material presets were measured: it is mechanics, not the imprint."""
    pad_l, pad_h = gel.pad_length_mm, gel.pad_height_mm
    pressed = gel.max_indentation_mm / 2
    if obj.shape == "cylinder":
        half = math.sqrt(2 * _radius_mm(obj) * pressed)
        low, high = pad_h / 2 - half, pad_h / 2 + half
        length = min(obj.length_mm, pad_l)
    elif obj.shape == "bag":
        reach = 2 * math.sqrt(2 * BAG_SURFACE_RADIUS_MM * pressed)
        high = GRASP_DEPTH_MM - BAG_SHOULDER_MM
        low = high - min(reach, obj.height_mm)
        length = min(reach, obj.length_mm, pad_l)
    else:
        high = GRASP_DEPTH_MM
        low = high - obj.height_mm
        length = min(obj.length_mm, pad_l)
    width = max(0.0, min(pad_h, high) - max(0.0, low))
    return min(1.0, max(0.2, length * width / (pad_l * pad_h)))


def lever_shares_n(obj: ObjectSpec, grasp_span_mm: float | None = None) -> tuple[float, float]:
    """The object's weight shared between agent 1 (at −span/2) and agent 2 (at +span/2) by the lever rule."""
    span = _span_mm(obj, grasp_span_mm)
    weight = obj.weight_n
    share_2 = weight * (0.5 + obj.com_offset_mm / span)
    return weight - share_2, share_2


def _span_mm(obj: ObjectSpec, grasp_span_mm: float | None) -> float:
    span = DEFAULT_SPAN_FRACTION * obj.length_mm if grasp_span_mm is None else float(grasp_span_mm)
    if not (math.isfinite(span) and 0 < span <= obj.length_mm):
        raise UsageError(f"grasp span {span:g} mm must lie in (0, {obj.length_mm:g}] mm for {obj.name}")
    if abs(obj.com_offset_mm) >= span / 2:
        raise UsageError(
            f"{obj.name}: centre of mass offset {obj.com_offset_mm:g} mm lies outside the grasp span "
            f"{span:g} mm; the grippers could not share its weight"
        )
    return span


def slip_opening_mm(
    obj: ObjectSpec,
    agent: int = 1,
    other_opening_mm: float | None = None,
    *,
    grasp_span_mm: float | None = None,
    gel: GelSpec | None = None,
) -> float:
    """The opening at which `agent`'s gripper starts to slip as it opens while the other gripper holds at
    `other_opening_mm` (None: the other holds firmly whatever it must). The ground truth for material presets.

    The gripper slips when its friction capacity falls below the load it must carry: its lever share, or more
    if the other gripper cannot carry the rest.
    """
    if obj.is_empty:
        raise UsageError("the empty entry has no slip opening: there is no object to slip")
    index = agent_index(agent)
    model = ContactModel(obj, gel or default_gel())
    shares = lever_shares_n(obj, grasp_span_mm)
    required_n = shares[index]
    if other_opening_mm is not None:
        if not math.isfinite(other_opening_mm) or other_opening_mm < 0:
            raise UsageError(f"other gripper's opening must be a finite number >= 0 mm, got {other_opening_mm}")
        other_capacity = 2 * obj.friction * model.force_n(obj.width_mm - other_opening_mm)
        required_n = max(required_n, obj.weight_n - other_capacity)
    return obj.width_mm - model.closure_mm(required_n / (2 * obj.friction))
