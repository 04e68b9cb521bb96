"""Synthetic GelSight Mini frames from the world's contact state, with their ground truth.

The look follows the real sensor at 320×240 (gelsight-mini.md): a smooth teal background with darker corners
and per-sensor gains, the pressed object's height map spread by the gel (a pyramid of blurs), shaded by three
coloured lights at azimuths 30°, 150° and 270°, a 9×7 marker grid that dilates away from the indentation and
shears under tangential load, then noise, MJPEG compression and dark first frames as switchable effects.

Everything a frame does not change (background, marker sizes, blur kernels, noise fields, bag textures) is
computed once per sensor; contact shapes are built as separable profiles so a frame costs a few milliseconds.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass

import cv2
import numpy as np

from gripkit.errors import UsageError
from gripkit.sim.catalog import GelSpec, ObjectSpec, default_gel
from gripkit.sim.grip import GRASP_DEPTH_MM
from gripkit.sim.profiles import band, blur_profile, dome, gaussian_kernel, hertz_profile
from gripkit.sim.texture import texture_depth_mm, texture_pattern
from gripkit.sim.world import ContactState

MARKER_COLUMNS = 9
MARKER_ROWS = 7
REFERENCE_SIZE = (320, 240)
"""The frame size the appearance figures below are measured at; other sizes scale them."""
BACKGROUND_RGB = (72.0, 105.0, 112.0)
MARKER_RGB = (35.0, 45.0, 40.0)
MARKER_PITCH_PX = 33.0
MARKER_FIRST_CENTRE_PX = (25.0, 19.0)
MARKER_DIAMETER_PX = (16.0, 19.0)
LIGHT_AZIMUTHS_DEG = (30.0, 150.0, 270.0)
LIGHT_ELEVATION_DEG = 20.0
LIGHT_RGB = ((1.0, 0.2, 0.12), (0.15, 0.5, 0.3), (0.15, 0.35, 1.0))
"""Red light at 30°, green at 150°, blue at 270°: a pressed shape shows a red rim on one side, blue on the
other."""
SHADING_GAIN = 300.0
INTERIOR_RGB = (26.0, 30.0, 30.0)
"""How much lighter the pressed interior is at full indentation."""
BLUR_SIGMAS_PX = (3.0, 7.0, 15.0)
BLUR_WEIGHTS = (0.4, 0.35, 0.25)
"""The gel's spreading of a sharp contact (a block's edge): a pyramid of Gaussian blurs (Taxim), at 320×240.
Curved objects and beans come with their elastic profile from the contact model and get only the first."""
DILATE_SIGMA_PX = 14.0
DILATE_GAIN_PX_PER_SLOPE = 14.0
DILATE_MAX_PX = 6.0
"""Markers move away from the indentation by this many px per unit slope of the (widely spread) surface,
saturating at the maximum."""
BULGE_FRACTION = 1.0
BULGE_SIGMA_PX = 9.0
"""The gel's bulge around a block's face: this fraction of the difference between its spread dent and a blur
this wide (a Mexican-hat profile: the dent inside, a raised ring just outside)."""
EDGE_RADIUS_MM = 0.8
"""Rounding of a rigid block's edge where it crosses the pad; a soft block's face rounds off by its own
compression on top of this, so its edge fades out."""
CONTACT_THRESHOLD = 0.02
"""Ground-truth contact: where the object's own profile reaches this fraction of the indentation."""
ANNULUS_LAG = 0.5
"""Partial slip (Cattaneo–Mindlin): the gel under the stick zone moves with the object, under the slipping annulus
it lags, by up to this share of the stick zone's displacement at the contact's edge (ASSUMED 0.3-0.7)."""
NOISE_MARGIN_PX = 48
"""Sensor noise is cut from one field this much larger than the frame, at a random offset per frame."""
STICK_SLIP_JITTER_PX = 0.6


@dataclass(frozen=True)
class RenderEffects:
    """Camera imperfections, each switchable: sensor noise, MJPEG compression, dark first frames."""

    noise_sigma: float = 2.0
    """Gaussian noise on 0..255 (0: off)."""
    jpeg_quality: int | None = 90
    """Round-trip each frame through JPEG at this quality (None: off)."""
    dark_frames: int = 8
    """The first frames after start ramp up from dark while exposure settles (0: off)."""

    @classmethod
    def none(cls) -> RenderEffects:
        """Clean frames: no noise, no compression, no dark start."""
        return cls(noise_sigma=0.0, jpeg_quality=None, dark_frames=0)


@dataclass(frozen=True)
class RenderedFrame:
    """One synthetic frame and what produced it."""

    image: np.ndarray
    """H×W×3 uint8 RGB."""
    contact_mask: np.ndarray
    """H×W bool: where the object touches the gel."""
    indentation_mm: np.ndarray
    """H×W float32: the gel surface's indentation in mm (slightly negative where it bulges around a contact)."""
    marker_positions_px: np.ndarray
    """63×2 float32 (x, y) marker centres in this frame, row-major from the top-left marker."""
    marker_displacement_px: np.ndarray
    """63×2 float32 displacement of each marker from its no-contact position."""


def _sensor_seed(serial: str, seed: int | None) -> list[int]:
    base = zlib.crc32(serial.encode("utf-8"))
    return [base] if seed is None else [base, int(seed)]


class TactileRenderer:
    """Renders one sensor's frames; two serials give noticeably different sensors (gains, lights, markers)."""

    def __init__(
        self,
        serial: str,
        *,
        frame_size: tuple[int, int] = REFERENCE_SIZE,
        seed: int | None = None,
        effects: RenderEffects = RenderEffects(),
        gel: GelSpec | None = None,
    ) -> None:
        width, height = int(frame_size[0]), int(frame_size[1])
        if width < 32 or height < 24:
            raise UsageError(f"tactile frame size must be at least 32×24 px, got {width}×{height}")
        self.serial = serial
        self.frame_size = (width, height)
        self.effects = effects
        self.gel = gel or default_gel()
        self._rng = np.random.default_rng(_sensor_seed(serial, seed))
        self._scale = width / REFERENCE_SIZE[0]
        self._mm_per_px_x = self.gel.pad_length_mm / width
        self._mm_per_px_y = self.gel.pad_height_mm / height
        self._xs = np.arange(width, dtype=np.float32)
        self._ys = np.arange(height, dtype=np.float32)
        self._make_markers()
        self._background_bgr = self._make_background()
        self._lights = self._make_lights()
        self._shading_matrix = np.ascontiguousarray(
            np.concatenate([self._lights[:, 3:], np.array([INTERIOR_RGB[::-1]], np.float32)], axis=0).T
        )
        self._marker_canvas = np.empty_like(self._background_bgr)
        self._marker_canvas[:] = self._marker_bgr
        self._rest_alpha = self._marker_alpha(self.marker_base_px)
        self._kernels = [gaussian_kernel(s * self._scale) for s in BLUR_SIGMAS_PX]
        self._dilate_kernel = gaussian_kernel(DILATE_SIGMA_PX * self._scale)
        self._bulge_kernel = gaussian_kernel(BULGE_SIGMA_PX * self._scale)
        if effects.noise_sigma > 0:
            self._noise = self._rng.normal(
                0.0, effects.noise_sigma, (height + NOISE_MARGIN_PX, width + NOISE_MARGIN_PX, 3)
            ).astype(np.float32)
        self._bag_textures: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._textures: dict[str, np.ndarray] = {}
        self._reference: np.ndarray | None = None

    # -- per-sensor constants -------------------------------------------------------------------------------

    def _make_background(self) -> np.ndarray:
        """Smooth teal with darker corners, a colour gradient from the LEDs and faint blotches (BGR float32),
        levelled so the whole frame, markers included, averages the real sensor's colour times its gains."""
        rng, (width, height) = self._rng, self.frame_size
        u = (self._xs / (width - 1) * 2 - 1)[None, :]
        v = (self._ys / (height - 1) * 2 - 1)[:, None]
        cx, cy = rng.uniform(-0.12, 0.12, 2)
        r2 = ((u - cx) ** 2 + (v - cy) ** 2) / 2.0
        vignette = 1.0 - rng.uniform(0.28, 0.42) * r2
        gains = rng.uniform(0.86, 1.14, 3)
        angle = rng.uniform(0, 2 * math.pi)
        ramp = u * math.cos(angle) + v * math.sin(angle)
        blotch = cv2.GaussianBlur(rng.normal(0, 1, (height, width)).astype(np.float32), (0, 0), 30 * self._scale)
        blotch *= 3.0 / max(float(np.abs(blotch).max()), 1e-6)
        marker_share = self._marker_share
        level = (1 - marker_share) * float(vignette.mean())
        channels = []
        for c, target in enumerate(BACKGROUND_RGB):
            base = (target * gains[c] - marker_share * MARKER_RGB[c]) / level
            channels.append(base * vignette + rng.uniform(-7, 7) * ramp + blotch)
        rgb = np.stack(channels, axis=-1).astype(np.float32)
        return np.ascontiguousarray(rgb[..., ::-1])

    def _make_lights(self) -> np.ndarray:
        """Per light: its direction (x, y, z in image axes, y down) and its BGR colour, with per-sensor gains."""
        elevation = math.radians(LIGHT_ELEVATION_DEG + self._rng.uniform(-4, 4))
        lights = []
        for azimuth_deg, rgb in zip(LIGHT_AZIMUTHS_DEG, LIGHT_RGB, strict=True):
            azimuth = math.radians(azimuth_deg + self._rng.uniform(-5, 5))
            gain = SHADING_GAIN * self._rng.uniform(0.85, 1.15)
            direction = (math.cos(azimuth) * math.cos(elevation), -math.sin(azimuth) * math.cos(elevation),
                         math.sin(elevation))
            lights.append((*direction, *(gain * c for c in rgb[::-1])))
        return np.array(lights, dtype=np.float32)

    def _make_markers(self) -> None:
        rng, s = self._rng, self._scale
        pitch = (MARKER_PITCH_PX + rng.uniform(-0.6, 0.6)) * s
        x0 = (MARKER_FIRST_CENTRE_PX[0] + rng.uniform(-2, 2)) * s
        y0 = (MARKER_FIRST_CENTRE_PX[1] + rng.uniform(-2, 2)) * self.frame_size[1] / REFERENCE_SIZE[1]
        rotation = math.radians(rng.uniform(-0.6, 0.6))
        cols, rows = np.meshgrid(np.arange(MARKER_COLUMNS), np.arange(MARKER_ROWS))
        gx, gy = cols.ravel() * pitch, rows.ravel() * pitch
        x = x0 + gx * math.cos(rotation) - gy * math.sin(rotation) + rng.normal(0, 0.4, gx.size)
        y = y0 + gx * math.sin(rotation) + gy * math.cos(rotation) + rng.normal(0, 0.4, gx.size)
        self.marker_base_px = np.stack([x, y], axis=-1).astype(np.float32)
        radius_px = rng.uniform(*MARKER_DIAMETER_PX, gx.size) * s / 2
        self._marker_radius_scaled = [round(r * 16) for r in radius_px.tolist()]  # cv2.circle at shift 4
        self._marker_share = float(np.sum(math.pi * radius_px**2)) / (self.frame_size[0] * self.frame_size[1])
        self._marker_bgr = np.array(MARKER_RGB[::-1], dtype=np.float32) * rng.uniform(0.9, 1.1)
        self._marker_cells = [np.clip(np.rint(self.marker_base_px[:, i]).astype(int), 0, n - 1)
                              for i, n in enumerate(self.frame_size)]

    def _bag_texture(self, obj: ObjectSpec) -> tuple[np.ndarray, np.ndarray]:
        """Coffee beans felt through the bag: smooth ellipsoid bumps with a crease, on a canvas taller than the
        pad so slip can slide it; (raw, gel-spread) heights in 0..1."""
        cached = self._bag_textures.get(obj.name)
        if cached is not None:
            return cached
        width, height = self.frame_size
        rng = np.random.default_rng([zlib.crc32(obj.name.encode()), *_sensor_seed(self.serial, None)])
        canvas_h = height + int(math.ceil(GRASP_DEPTH_MM / self._mm_per_px_y)) + 8
        yy, xx = np.mgrid[0:canvas_h, 0:width].astype(np.float32)
        texture = np.full((canvas_h, width), 0.35, dtype=np.float32)
        bean_l, bean_w = obj.grain_length_mm / self._mm_per_px_x, obj.grain_width_mm / self._mm_per_px_y
        count = int(canvas_h * width / (bean_l * bean_w) * 1.6) + 2
        for _ in range(count):
            cx, cy = rng.uniform(-bean_l / 2, width + bean_l / 2), rng.uniform(0, canvas_h)
            angle = rng.uniform(0, math.pi)
            du, dv = xx - cx, yy - cy
            a = (du * math.cos(angle) + dv * math.sin(angle)) / (bean_l / 2)
            b = (-du * math.sin(angle) + dv * math.cos(angle)) / (bean_w / 2)
            bump = np.sqrt(np.clip(1 - a * a - b * b, 0, None)) * (1 - 0.55 * np.exp(-(b * b) / 0.02))
            np.maximum(texture, bump, out=texture)
        spread = cv2.GaussianBlur(texture, (0, 0), BLUR_SIGMAS_PX[0] * self._scale)  # rigid beans: the gel follows
        self._bag_textures[obj.name] = (texture, spread.astype(np.float32))
        return self._bag_textures[obj.name]

    def _texture(self, obj: ObjectSpec) -> np.ndarray | None:
        """The object's unit surface relief on a canvas taller than the pad (slip slides it), None if smooth."""
        if obj.texture == "smooth":
            return None
        if obj.name not in self._textures:
            width, height = self.frame_size
            rows = height + int(math.ceil(GRASP_DEPTH_MM / self._mm_per_px_y)) + 8
            pattern = texture_pattern(obj, (width, rows), (self._mm_per_px_x, self._mm_per_px_y), self.serial)
            self._textures[obj.name] = cv2.GaussianBlur(pattern, (0, 0), 0.7 * self._scale)  # the gel's coating
        return self._textures[obj.name]

    # -- per-frame rendering --------------------------------------------------------------------------------

    def reference_image(self) -> np.ndarray:
        """The no-contact frame without noise or dark start (compression applied if enabled): H×W×3 RGB."""
        if self._reference is None:
            self._reference = self._finish(self._draw_markers(self._background_bgr, None))
        return self._reference.copy()

    def render(self, contact: ContactState, obj: ObjectSpec | None, frame_index: int) -> RenderedFrame:
        """The frame a sensor shows for `contact` on `obj`; `frame_index` counts frames since the sensor started
        (it drives the dark start and selects the noise field)."""
        width, height = self.frame_size
        depth_mm = self._depth_mm(contact)
        touching = contact.in_contact and obj is not None and not obj.is_empty and depth_mm > 1e-4
        if touching:
            raw, spread, wide_x, wide_y = self._height_maps(contact, obj)
            shear_rows = self._shear_rows_px(contact, wide_y)
            spread = self._dragged(spread, shear_rows, wide_x[0])
            canvas = self._shade(spread)
            mask = raw > CONTACT_THRESHOLD * depth_mm
            displacement = self._marker_displacement(contact, wide_x, wide_y, shear_rows, frame_index)
        else:
            canvas = self._background_bgr
            spread = np.zeros((height, width), dtype=np.float32)
            mask = np.zeros((height, width), dtype=bool)
            displacement = np.zeros_like(self.marker_base_px)
        positions = self.marker_base_px + displacement
        canvas = self._draw_markers(canvas, positions if touching else None)
        if self.effects.dark_frames and frame_index < self.effects.dark_frames:
            canvas *= 0.15 + 0.85 * max(frame_index, 0) / self.effects.dark_frames
        if self.effects.noise_sigma > 0:
            dy, dx = self._rng.integers(NOISE_MARGIN_PX + 1, size=2)
            canvas += self._noise[dy:dy + height, dx:dx + width]
        return RenderedFrame(
            image=self._finish(canvas),
            contact_mask=mask,
            indentation_mm=spread,
            marker_positions_px=positions,
            marker_displacement_px=displacement,
        )

    def _height_maps(
        self, contact: ContactState, obj: ObjectSpec
    ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """(object profile, gel surface) in mm, and the widely spread x/y profiles with their slopes that move
        the markers. Shapes are separable profiles (x along the object, y along gravity)."""
        width, height = self.frame_size
        depth = self._depth_mm(contact)
        length_px = contact.contact_length_mm / self._mm_per_px_x
        centre_y = height - contact.patch_centre_mm / self._mm_per_px_y
        half_y = contact.contact_width_mm / self._mm_per_px_y / 2
        axis_y = height - contact.imprint_axis_mm / self._mm_per_px_y
        imprint_half_y = contact.imprint_half_width_mm / self._mm_per_px_y
        edge = contact.imprint_edge_fraction
        if obj.shape == "cylinder":
            # Hertz: the gel follows the cylinder across the patch, then relaxes; flat along the axis
            py, raw_y = hertz_profile(self._ys, axis_y, imprint_half_y, edge)
            px = band(self._xs, width / 2, length_px / 2, 0.5 / self._mm_per_px_x, width)
        elif obj.shape == "bag":
            py = raw_y = dome(self._ys, axis_y, imprint_half_y)
            px = dome(self._xs, width / 2, length_px / 2)
        else:
            # the band of a tilted face: deepest at the edge that touched first, shallower (or nothing) towards
            # its far end; a soft block's edge rounds off by its own compression
            rounding_mm = EDGE_RADIUS_MM + contact.object_compression_mm
            ramp = np.clip(1 - (1 - edge) * (self._ys - axis_y) / max(2 * imprint_half_y, 1e-3), edge, 1.0)
            py = raw_y = band(self._ys, centre_y, half_y, rounding_mm / self._mm_per_px_y, height) * ramp
            px = band(self._xs, width / 2, length_px / 2, rounding_mm / self._mm_per_px_x, width)
        py, px, raw_y = py.astype(np.float32), px.astype(np.float32), raw_y.astype(np.float32)
        if obj.shape == "block":
            spread_y, spread_x = self._spread(py), self._spread(px)
        else:
            spread_y, spread_x = blur_profile(py, self._kernels[0]), blur_profile(px, self._kernels[0])
        if obj.shape == "bag":
            texture, texture_spread = self._bag_texture(obj)
            top = int(round(texture.shape[0] - height - contact.slip_mm / self._mm_per_px_y))
            top = min(max(top, 0), texture.shape[0] - height)
            raw = depth * np.multiply.outer(raw_y, px) * texture[top:top + height]
            spread = depth * np.multiply.outer(spread_y, spread_x) * texture_spread[top:top + height]
        else:
            raw = depth * np.multiply.outer(raw_y, px)
            spread = depth * np.multiply.outer(spread_y, spread_x)
            texture = self._texture(obj)
            if texture is not None:
                top = int(round(texture.shape[0] - height - contact.slip_mm / self._mm_per_px_y))
                top = min(max(top, 0), texture.shape[0] - height)
                pressure = contact.peak_pressure_mpa / max(depth, 1e-9) * raw
                spread += texture_depth_mm(obj, self.gel.youngs_modulus_mpa, pressure) * texture[top:top + height]
        if obj.shape == "block":
            # a face wider than the gel is thick presses a thin incompressible layer: what it pushes in rises in a
            # ring around it (a difference of the gel's spread and a wider blur, positive inside, negative just
            # outside). A Hertz contact is narrower than the layer is thick: its profile already sinks in outside.
            wider = depth * np.multiply.outer(
                blur_profile(py, self._bulge_kernel), blur_profile(px, self._bulge_kernel)
            )
            spread += BULGE_FRACTION * (spread - wider)
        wide_y, wide_x = blur_profile(py, self._dilate_kernel), blur_profile(px, self._dilate_kernel)
        return (
            raw.astype(np.float32),
            spread.astype(np.float32),
            (wide_x, np.gradient(wide_x)),
            (wide_y, np.gradient(wide_y)),
        )

    def _depth_mm(self, contact: ContactState) -> float:
        """The rendered indentation: the gel's, up to where it bottoms out on the acrylic."""
        return min(contact.gel_indentation_mm, self.gel.max_indentation_mm)

    def _spread(self, profile: np.ndarray) -> np.ndarray:
        return sum(w * blur_profile(profile, k) for w, k in zip(BLUR_WEIGHTS, self._kernels, strict=True))

    def _shade(self, surface_mm: np.ndarray) -> np.ndarray:
        """Background plus three-light shading of the indented gel and a lighter interior (BGR float32).

        The gel surface is smooth (blurred by at least a few px), so it is shaded at half resolution and the
        shading scaled back up: a quarter of the work for the same look."""
        width, height = self.frame_size
        small = cv2.resize(surface_mm, (width // 2, height // 2), interpolation=cv2.INTER_AREA)
        gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3, scale=1 / (16 * self._mm_per_px_x))
        gy = cv2.Sobel(small, cv2.CV_32F, 0, 1, ksize=3, scale=1 / (16 * self._mm_per_px_y))
        inv_norm = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
        terms = [(gx * lx + gy * ly + lz) * inv_norm - lz for lx, ly, lz in self._lights[:, :3]]
        terms.append(small * (1.0 / self.gel.max_indentation_mm))
        shading = cv2.transform(cv2.merge(terms), self._shading_matrix)
        return cv2.add(self._background_bgr, cv2.resize(shading, (width, height), interpolation=cv2.INTER_LINEAR))

    def _shear_rows_px(self, contact: ContactState, wide_y: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Per image row, the gel's displacement along gravity (px) under the tangential load, for a column at the
        middle of the contact: the stick zone moves with the object, the slipping annulus outside it lags
        (`ANNULUS_LAG`), and the gel beyond the contact follows as it spreads (Cattaneo–Mindlin)."""
        height = self.frame_size[1]
        shear_px = contact.shear_mm / self._mm_per_px_y
        if shear_px <= 0:
            return np.zeros(height, np.float32)
        centre = height - contact.patch_centre_mm / self._mm_per_px_y
        half = max(contact.contact_width_mm / self._mm_per_px_y / 2, 1.0)
        reach = np.abs(self._ys - centre) / half
        stick = min(max(contact.stick_fraction, 0.0), 1.0)
        lag = np.clip((reach - stick) / max(1.0 - stick, 1e-6), 0.0, 1.0)
        return (shear_px * wide_y[0] * (1.0 - ANNULUS_LAG * lag)).astype(np.float32)

    def _dragged(self, surface: np.ndarray, shear_rows: np.ndarray, along_x: np.ndarray) -> np.ndarray:
        """The imprint carried along by the gel's tangential displacement (the stick zone drags it)."""
        if float(shear_rows.max(initial=0.0)) < 0.05:
            return surface
        width, height = self.frame_size
        grid_x = np.broadcast_to(self._xs[None, :], (height, width))
        grid_y = self._ys[:, None] - np.multiply.outer(shear_rows, along_x.astype(np.float32))
        return cv2.remap(surface, np.ascontiguousarray(grid_x), grid_y.astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def _marker_displacement(
        self,
        contact: ContactState,
        wide_x: tuple[np.ndarray, np.ndarray],
        wide_y: tuple[np.ndarray, np.ndarray],
        shear_rows: np.ndarray,
        frame_index: int,
    ) -> np.ndarray:
        """Dilate (away from the indentation, with its slope) plus shear along gravity (with the load, the annulus
        lagging the stick zone), both Gaussian-spread fields sampled at the markers; a sliding contact adds
        stick-slip flicker."""
        cx, cy = self._marker_cells
        depth = self._depth_mm(contact)
        weight = wide_y[0][cy] * wide_x[0][cx]
        slope_x = depth * wide_y[0][cy] * wide_x[1][cx] / self._mm_per_px_x
        slope_y = depth * wide_y[1][cy] * wide_x[0][cx] / self._mm_per_px_y
        gain, limit = DILATE_GAIN_PX_PER_SLOPE * self._scale, DILATE_MAX_PX * self._scale
        dilate = -gain * np.stack([slope_x, slope_y], axis=-1)
        size = np.linalg.norm(dilate, axis=-1, keepdims=True)
        dilate *= limit * np.tanh(size / limit) / np.maximum(size, 1e-9)  # the gel stretches only so far
        displacement = dilate
        displacement[:, 1] += shear_rows[cy] * wide_x[0][cx]
        if contact.slipping:
            displacement += self._rng.normal(0, STICK_SLIP_JITTER_PX * self._scale, displacement.shape) * weight[
                :, None
            ]
        return displacement.astype(np.float32)

    def _marker_alpha(self, positions: np.ndarray) -> np.ndarray:
        """Coverage (0..1, float32 H×W) of the dark soft-edged marker discs at these positions."""
        width, height = self.frame_size
        coverage = np.zeros((height, width), dtype=np.uint8)
        shift = 4
        scale = 1 << shift
        for (x, y), radius in zip(positions.tolist(), self._marker_radius_scaled, strict=True):
            cv2.circle(coverage, (round(x * scale), round(y * scale)), radius, 255, -1, cv2.LINE_AA, shift)
        return cv2.GaussianBlur(coverage, (5, 5), 1.0).astype(np.float32) * (1 / 255)

    def _draw_markers(self, canvas: np.ndarray, positions: np.ndarray | None) -> np.ndarray:
        """The canvas with the markers blended in; `None` draws them at rest (their coverage is cached)."""
        if positions is None:
            alpha = self._rest_alpha
        else:
            alpha = self._marker_alpha(positions)
        return cv2.blendLinear(canvas, self._marker_canvas, 1 - alpha, alpha)

    def _finish(self, canvas_bgr: np.ndarray) -> np.ndarray:
        """Saturate to uint8, compress like the camera's MJPEG stream if enabled, and deliver RGB."""
        image = np.clip(canvas_bgr, 0, 255, out=canvas_bgr).astype(np.uint8)
        if self.effects.jpeg_quality is not None:
            ok, encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(self.effects.jpeg_quality)])
            if ok:
                image = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
