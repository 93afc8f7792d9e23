"""Pictures drawn with Pillow: a camera framed on the whole run, particles as dots, springs as
lines coloured by strain (blue compressed, grey at rest, red stretched), walls as thick grey
lines, mouse springs as lines to a cross at their target; the scene's name and the clock in the
corners, and optionally a trail of each particle's recent positions."""

from __future__ import annotations

import math

import numpy as np

#: The views: which axes are drawn as (right, up); "3d" is an oblique view of all three.
VIEWS = ("xy", "xz", "yz", "3d")
#: Strain at which a spring's colour is fully blue or red.
FULL_STRAIN = 0.1
BACKGROUND, INK, WALL = (255, 255, 255), (30, 30, 30), (150, 150, 150)


def project(points: np.ndarray, view: str) -> np.ndarray:
    """(n, 2) view coordinates [m] of (n, d) points: two axes, or for "3d" a view from azimuth
    35° and elevation 25°."""
    p = np.zeros((len(points), 3))
    p[:, : points.shape[1]] = points
    if view != "3d":
        return p[:, ["xyz".index(view[0]), "xyz".index(view[1])]]
    az, el = math.radians(35.0), math.radians(25.0)
    right = np.array([math.cos(az), 0.0, -math.sin(az)])
    up = np.array([-math.sin(el) * math.sin(az), math.cos(el), -math.sin(el) * math.cos(az)])
    return np.column_stack([p @ right, p @ up])


class Camera:
    """View coordinates → pixels, framing ``bounds`` (low, high corners [m]) in a width × height
    image with a margin, the same scale on both axes."""

    def __init__(self, low: np.ndarray, high: np.ndarray, width: int, height: int):
        span = np.maximum(high - low, 1e-9 * max(1.0, float(np.max(np.abs(high)))))
        self.scale = 0.9 * min(width / span[0], height / span[1])
        self.centre = (low + high) / 2
        self.size = np.array([width, height], float)

    def pixels(self, q: np.ndarray) -> np.ndarray:
        offset = (q - self.centre) * self.scale
        return np.column_stack([self.size[0] / 2 + offset[:, 0], self.size[1] / 2 - offset[:, 1]])


def strain_colour(strain: float) -> tuple[int, int, int]:
    s = max(-1.0, min(1.0, strain / FULL_STRAIN))
    grey = np.array([120, 120, 120], float)
    towards = np.array([220, 40, 40] if s > 0 else [40, 90, 220], float)
    return tuple(int(c) for c in grey + abs(s) * (towards - grey))


def draw(picture, camera: Camera, view: str, *, title: str, trail: list[np.ndarray] = ()):
    """The Pillow image of one Picture; ``trail``: earlier positions of the particles (oldest first)."""
    from PIL import Image, ImageDraw

    width, height = (int(v) for v in camera.size)
    image = Image.new("RGB", (width, height), BACKGROUND)
    pen = ImageDraw.Draw(image)
    dot = max(2.0, min(width, height) / 160)
    for point, normal in picture.walls:
        _wall(pen, camera, view, np.asarray(point, float), np.asarray(normal, float), width)
    for old in trail:
        for u, w in camera.pixels(project(old, view)):
            pen.point((u, w), fill=(190, 190, 230))
    xy = camera.pixels(project(picture.x, view))
    for a, b, s in zip(picture.a.tolist(), picture.b.tolist(), picture.strain.tolist()):
        pen.line([tuple(xy[a]), tuple(xy[b])], fill=strain_colour(s), width=max(1, int(dot / 2)))
    for u, w in xy:
        pen.ellipse([u - dot, w - dot, u + dot, w + dot], fill=INK)
    for row, target in picture.mouse:
        (tu, tw), = camera.pixels(project(np.asarray([target], float), view))
        pen.line([tuple(xy[row]), (tu, tw)], fill=(0, 150, 0), width=2)
        pen.line([(tu - dot * 2, tw), (tu + dot * 2, tw)], fill=(0, 150, 0), width=2)
        pen.line([(tu, tw - dot * 2), (tu, tw + dot * 2)], fill=(0, 150, 0), width=2)
    pen.text((8, 6), title, fill=INK)
    clock = f"t = {picture.t:.3f} s"
    pen.text((width - 8 - pen.textlength(clock), 6), clock, fill=INK)
    return image


def _wall(pen, camera: Camera, view: str, point: np.ndarray, normal: np.ndarray, width: int) -> None:
    """A wall's plane as a thick line where it crosses the view (none for a plane facing it)."""
    n = project(normal[None, :], view)[0]
    if float(np.hypot(*n)) < 0.3 * float(np.linalg.norm(normal)):
        return  # seen face-on: it would cover the picture
    along = np.array([-n[1], n[0]]) / float(np.hypot(*n))
    centre = project(point[None, :], view)[0]
    reach = 2.0 * width / camera.scale
    ends = camera.pixels(np.array([centre - reach * along, centre + reach * along]))
    pen.line([tuple(ends[0]), tuple(ends[1])], fill=WALL, width=4)


def bounds(pictures: list, view: str) -> tuple[np.ndarray, np.ndarray]:
    """The box [m] around every particle of every picture in the view."""
    points = np.concatenate([project(p.x, view) for p in pictures])
    return points.min(axis=0), points.max(axis=0)
