"""ROS map_server occupancy grids: ``map.yaml`` + PGM/PNG -> free space polygons (map frame, m).

The pixel rules are map_server's (nav2 ``map_io.cpp`` ``loadMapFromFile``), kept exactly: the
shade of a pixel is the mean of its colour channels (in trinary mode with an alpha channel, the
opacity is averaged in too), ``occ = shade`` if ``negate`` else ``1 - shade``; trinary: occupied
when ``occupied_thresh < occ``, free when ``occ < free_thresh``, else unknown; scale: a pixel that
is not opaque is unknown, values between the thresholds are scaled to 1..99; raw: the value
``round(255 shade)`` itself when it is 0..100, else unknown. Only cells of value 0 are free for
lpmav; unknown cells (-1) are obstacles unless ``unknown_free``; values 1..99 are obstacles.

``origin`` is the map-frame pose of the lower-left pixel's outer corner, ``[x, y, yaw]``, yaw
counter-clockwise in radians; image row 0 is the top of the map.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from shapely.geometry import Polygon

from ..errors import MapError
from . import Source

Mode = Literal["trinary", "scale", "raw"]
FREE, OCCUPIED, UNKNOWN = 0, 100, -1


@dataclass(frozen=True, slots=True)
class GridMeta:
    """A map_server ``map.yaml``: resolution in m/pixel, origin ``(x_m, y_m, yaw_rad)``."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: Mode


def parse_meta(data: object, source: str) -> GridMeta:
    """Check a parsed ``map.yaml`` (what YAML produced). Raises MapError naming the key."""
    if not isinstance(data, Mapping):
        raise MapError(source, "expected a map_server map.yaml (a mapping with image, "
                       "resolution, origin, ...)")
    for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
        if key not in data:
            raise MapError(source, f"{key}: missing (map_server requires it)")
    image = data["image"]
    if not isinstance(image, str) or not image:
        raise MapError(source, "image: expected the image file name")
    resolution = _num(data["resolution"], "resolution", source)
    if not resolution > 0:
        raise MapError(source, f"resolution: expected metres per pixel > 0, got {resolution:g}")
    origin = data["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise MapError(source, "origin: expected [x, y, yaw] (3 numbers)")
    ox, oy, yaw = (_num(v, f"origin[{i}]", source) for i, v in enumerate(origin))
    occ, free = (_num(data[k], k, source) for k in ("occupied_thresh", "free_thresh"))
    for key, value in (("occupied_thresh", occ), ("free_thresh", free)):
        if not 0.0 <= value <= 1.0:
            raise MapError(source, f"{key}: expected a probability in [0, 1], got {value:g}")
    if not free < occ:
        raise MapError(source, f"free_thresh {free:g} must be below occupied_thresh {occ:g}")
    negate = data.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise MapError(source, f"negate: expected 0 or 1, got {negate!r}")
    mode = str(data.get("mode", "trinary")).lower()
    if mode not in ("trinary", "scale", "raw"):
        raise MapError(source, f"mode: expected trinary, scale or raw, got {data['mode']!r}")
    return GridMeta(image=image, resolution=resolution, origin=(ox, oy, yaw), negate=bool(negate),
                    occupied_thresh=occ, free_thresh=free, mode=mode)  # type: ignore[arg-type]


def _num(value: object, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MapError(source, f"{key}: expected a number, got {value!r}")
    return float(value)


def occupancy(pixels: np.ndarray, meta: GridMeta, *, max_value: int = 255) -> np.ndarray:
    """map_server's OccupancyGrid values (int8: -1, 0..100) of an image, rows top first.

    Parameters
    ----------
    pixels : (rows, cols) grey, or (rows, cols, channels) with channels 2 (grey + alpha),
        3 (RGB) or 4 (RGBA); integers 0..max_value.
    """
    px = np.asarray(pixels, dtype=np.float64) / max_value
    if px.ndim == 2:
        px = px[:, :, None]
    alpha = px.shape[2] in (2, 4)
    colour = px[:, :, :-1] if alpha else px
    if colour.shape[2] == 1:
        colour = np.repeat(colour, 3, axis=2)      # map_server reads red, green, blue of a grey
    channels = colour
    if meta.mode == "trinary" and alpha:
        channels = np.concatenate([colour, px[:, :, -1:]], axis=2)  # opacity averaged in
    shade = channels.mean(axis=2)
    occ = shade if meta.negate else 1.0 - shade
    out = np.full(shade.shape, UNKNOWN, np.int8)
    if meta.mode == "raw":
        value = np.round(shade * 255.0)
        ok = (value >= 0) & (value <= 100)
        out[ok] = value[ok].astype(np.int8)
        return out
    occupied, free = meta.occupied_thresh < occ, occ < meta.free_thresh
    out[occupied] = OCCUPIED
    out[free & ~occupied] = FREE
    if meta.mode == "scale":
        between = ~occupied & ~free
        scaled = np.rint((occ - meta.free_thresh)
                         / (meta.occupied_thresh - meta.free_thresh) * 100.0)
        out[between] = scaled[between].astype(np.int8)
        if alpha:
            out[px[:, :, -1] < 1.0] = UNKNOWN
    return out


def free_mask(values: np.ndarray, *, unknown_free: bool = False) -> np.ndarray:
    """True where lpmav may fly: value 0, or -1 too with ``unknown_free``."""
    free: np.ndarray = values == FREE
    return free | (values == UNKNOWN) if unknown_free else free


def read_meta(path: Path) -> GridMeta:
    """Read a ``map.yaml``. Raises MapError naming the file."""
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as e:
        raise MapError(path.name, _one_line(e)) from None
    return parse_meta(data, path.name)


def read_image(path: Path, source: str) -> tuple[np.ndarray, int]:
    """The pixels of a PGM/PNG/BMP (rows top first) and their maximum value (255 or 65535)."""
    from PIL import Image, UnidentifiedImageError  # Pillow comes with matplotlib

    try:
        with Image.open(path) as im:
            im.load()
            if im.mode in ("I;16", "I;16B", "I"):
                return np.asarray(im, dtype=np.int64), 65535
            if im.mode in ("L", "LA", "RGB", "RGBA"):
                return np.asarray(im), 255
            rgb = im.convert("RGBA" if "A" in im.mode or "transparency" in im.info else "RGB")
            return np.asarray(rgb), 255
    except FileNotFoundError:
        raise MapError(source, f"image: {path} does not exist") from None
    except (OSError, UnidentifiedImageError, ValueError) as e:
        raise MapError(source, f"image: {path.name} cannot be read ({_one_line(e)})") from None


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def pixel_to_map(meta: GridMeta) -> tuple[float, float, float, float, float, float]:
    """Affine (a, b, d, e, xoff, yoff) from lower-left-corner pixel metres to the map frame."""
    ox, oy, yaw = meta.origin
    c, s = math.cos(yaw), math.sin(yaw)
    return (c, -s, s, c, ox, oy)


def mask_polygons(mask: np.ndarray, resolution: float) -> list[Polygon]:
    """Polygons (with holes) of the True pixels, in lower-left-corner metres, on pixel edges.

    Marching squares (contourpy) through the pixel centres at level 0.5 puts every wall on the
    edge between a free and a blocked pixel but cuts each corner by a half-pixel diagonal; the
    corner is put back (``_staircase``), so the outline is the pixels' own: a mitred closing of
    it is then exact (``clean.close_gaps``). Where two blocked pixels touch only at a corner, the
    level sits just above 0.5 so that they stay joined (a one-pixel diagonal wall is a wall).
    """
    import contourpy

    z = np.zeros((mask.shape[0] + 2, mask.shape[1] + 2))
    z[1:-1, 1:-1] = mask[::-1, :]                     # rows bottom first: y grows with the index
    # padded index i is pixel i - 1, whose centre lies at i - 0.5 in pixel-edge units
    xs = np.arange(z.shape[1]) - 0.5
    ys = np.arange(z.shape[0]) - 0.5
    gen = contourpy.contour_generator(xs, ys, z, fill_type=contourpy.FillType.OuterOffset,
                                      name="serial")
    filled: Any = gen.filled(0.5 + 1e-6, 2.0)
    points, offsets = filled[0], filled[1]
    out = []
    for pts, offs in zip(points, offsets):
        rings = [_staircase(pts[offs[i]:offs[i + 1]]) * resolution for i in range(len(offs) - 1)]
        out.append(Polygon(rings[0], rings[1:]))
    return out


def _staircase(ring: np.ndarray) -> np.ndarray:
    """A marching-squares ring (pixel-edge units) with the cut corners put back.

    Every vertex is the middle of a pixel side: integer x on a vertical side, integer y on a
    horizontal one. A diagonal step joins one of each; the pixel corner between them has the
    integer coordinate of both.
    """
    r = np.round(np.asarray(ring, dtype=np.float64) * 2.0) / 2.0
    if len(r) > 1 and (r[0] == r[-1]).all():
        r = r[:-1]
    nxt = np.roll(r, -1, axis=0)
    diagonal = (r[:, 0] != nxt[:, 0]) & (r[:, 1] != nxt[:, 1])
    on_vertical = r[:, 0] == np.round(r[:, 0])
    corner = np.where(on_vertical[:, None], np.c_[r[:, 0], nxt[:, 1]], np.c_[nxt[:, 0], r[:, 1]])
    at = np.nonzero(diagonal)[0]
    return np.insert(r, at + 1, corner[at], axis=0)


def read_source(path: Path, *, unknown_free: bool = False, free_thresh: float | None = None,
                occupied_thresh: float | None = None) -> Source:
    """Read ``map.yaml`` and its image into a raw free space in the map frame."""
    from shapely import affinity
    from shapely.geometry import MultiPolygon

    meta = read_meta(path)
    if free_thresh is not None or occupied_thresh is not None:
        meta = parse_meta({"image": meta.image, "resolution": meta.resolution,
                           "origin": list(meta.origin), "negate": int(meta.negate),
                           "mode": meta.mode,
                           "free_thresh": meta.free_thresh if free_thresh is None else free_thresh,
                           "occupied_thresh": (meta.occupied_thresh if occupied_thresh is None
                                               else occupied_thresh)}, path.name)
    image_path = Path(meta.image).expanduser()
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    pixels, max_value = read_image(image_path, path.name)
    values = occupancy(pixels, meta, max_value=max_value)
    notes = _grey_note(pixels, values, meta, path.name)
    mask = free_mask(values, unknown_free=unknown_free)
    a, b, d, e, xoff, yoff = pixel_to_map(meta)
    free = [affinity.affine_transform(p, [a, b, d, e, xoff, yoff])
            for p in mask_polygons(mask, meta.resolution)]
    rows, cols = values.shape
    counts = {k: int((values == v).sum()) for k, v in (("free", FREE), ("occupied", OCCUPIED),
                                                         ("unknown", UNKNOWN))}
    describe = (f"{image_path.name}, {cols} x {rows} px at {meta.resolution:g} m, origin "
                f"[{meta.origin[0]:g}, {meta.origin[1]:g}, {meta.origin[2]:g}], {meta.mode}, "
                f"negate {int(meta.negate)}, thresholds {meta.free_thresh:g}/"
                f"{meta.occupied_thresh:g}; {counts['free']} free, {counts['occupied']} occupied, "
                f"{counts['unknown']} unknown px (unknown as "
                f"{'free' if unknown_free else 'obstacle'})")
    return Source(kind="grid", name=path.name, free=MultiPolygon(free) if free else Polygon(),
                  describe=describe, unit_m=meta.resolution, notes=notes,
                  backdrop=(values, meta))


def _grey_note(pixels: np.ndarray, values: np.ndarray, meta: GridMeta,
               source: str) -> tuple[str, ...]:
    """nav2's map_saver writes unknown as grey 205 with free_thresh 0.25, which reads as free."""
    if meta.mode != "trinary" or meta.negate or np.asarray(pixels).ndim != 2:
        return ()
    grey = np.asarray(pixels) == 205
    if not grey.any() or not (values[grey] == FREE).all():
        return ()
    share = 100.0 * grey.mean()
    return ((f"warning: {source}: free_thresh {meta.free_thresh:g} reads the grey 205 pixels "
             f"({share:.0f} % of the map: map_saver's 'unknown') as free, as map_server does; "
             "pass --free-thresh 0.196 to treat them as unknown"),)
