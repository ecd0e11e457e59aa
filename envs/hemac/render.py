"""RGB frames of one HeMAC copy, drawn with Pillow (no window, no pygame).

Shown: the map, the search area (dark fill, red outline), roads (grey), the base (blue), obstacles (red), targets
(green; cyan while an observer sees them), the broadcast slot (yellow cross), drones with their 50-unit capture
circle and a charge bar, observers with their detection cone. The cone drawn is the real detection cone
(±hfov/2); the reference draws one twice as wide.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from envs.hemac.config import ScenarioConfig
from envs.hemac.core import road_segments

BACKGROUND = (34, 58, 34)
SEARCH_FILL = (24, 40, 30)
SEARCH_EDGE = (200, 40, 40)
ROAD = (120, 120, 120)
BASE = (40, 90, 220)
OBSTACLE = (190, 40, 40)
TARGET = (60, 220, 60)
TARGET_SEEN = (60, 230, 230)
DRONE = (250, 250, 250)
OBSERVER = (250, 170, 40)
CONE = (250, 210, 90)
BROADCAST = (250, 240, 60)


def render_frame(cfg: ScenarioConfig, snap: dict[str, Any], size: int = 500) -> np.ndarray:
    """An (H, W, 3) uint8 frame of the state snapshot ``snap`` (from ``HeMACCore.snapshot``)."""
    s = size / max(cfg.area_width, cfg.area_height)
    w_px, h_px = round(cfg.area_width * s), round(cfg.area_height * s)
    img = Image.new("RGB", (w_px, h_px), BACKGROUND)
    d = ImageDraw.Draw(img, "RGBA")

    def p(x: float, y: float) -> tuple[float, float]:
        # world frame (y up) -> image pixels (y down)
        return (x * s, (cfg.area_height - y) * s)

    d.polygon([p(x, y) for x, y in cfg.search_area], fill=SEARCH_FILL, outline=SEARCH_EDGE, width=2)
    for x0, y0, x1, y1 in road_segments(cfg):
        d.line([p(x0, y0), p(x1, y1)], fill=ROAD, width=max(2, round(6 * s)))
    bx, by = snap["base"]
    bh = cfg.base_size / 2
    d.rectangle([p(bx - bh, by + bh), p(bx + bh, by - bh)], outline=BASE, fill=(*BASE, 90), width=2)
    for x0, y0, x1, y1 in snap["obstacles"]:
        d.rectangle([p(x0, y1), p(x1, y0)], fill=OBSTACLE)

    half = cfg.observer_hfov / 2
    rng_px = cfg.observer_sensing_range * s
    for k, ((ox, oy), head) in enumerate(zip(snap["observer_pos"], snap["observer_heading"], strict=True)):
        cx, cy = p(ox, oy)
        # PIL angles are degrees clockwise from +x in image space; world angles are counter-clockwise.
        start = -math.degrees(head + half)
        end = -math.degrees(head - half)
        seen = snap["observer_sees"][k] >= 0
        d.pieslice(
            [cx - rng_px, cy - rng_px, cx + rng_px, cy + rng_px],
            start,
            end,
            fill=(*CONE, 110 if seen else 50),
            outline=(*CONE, 200),
        )
        r = cfg.observer_size / 2 * s
        tip = (cx + 2 * r * math.cos(head), cy - 2 * r * math.sin(head))
        d.ellipse([cx - r, cy - r, cx + r, cy + r], fill=OBSERVER)
        d.line([(cx, cy), tip], fill=OBSERVER, width=2)

    seen_targets = {int(t) for t in snap["observer_sees"] if t >= 0}
    tr = max(cfg.target_size / 2 * s, 3)
    for t, (tx, ty) in enumerate(snap["target_pos"]):
        cx, cy = p(tx, ty)
        d.rectangle([cx - tr, cy - tr, cx + tr, cy + tr], fill=TARGET_SEEN if t in seen_targets else TARGET)

    mx, my = p(*snap["comm"])
    d.line([(mx - 5, my - 5), (mx + 5, my + 5)], fill=BROADCAST, width=2)
    d.line([(mx - 5, my + 5), (mx + 5, my - 5)], fill=BROADCAST, width=2)

    cr = cfg.drone_capture_radius * s
    for (x, y), charge, charging in zip(snap["drone_pos"], snap["drone_charge"], snap["drone_charging"], strict=True):
        cx, cy = p(x, y)
        d.ellipse([cx - cr, cy - cr, cx + cr, cy + cr], outline=(*DRONE, 160), width=1)
        d.ellipse([cx - 4, cy - 4, cx + 4, cy + 4], fill=BASE if charging else DRONE)
        frac = float(charge) / cfg.drone_max_charge
        d.rectangle([cx - 8, cy - 10, cx - 8 + 16 * frac, cy - 8], fill=(80, 220, 80) if frac > 0.2 else (230, 60, 60))
    d.text((4, 4), f"cycle {snap['frame']}", fill=(255, 255, 255))
    return np.asarray(img, dtype=np.uint8)


def save_gif(frames: list[np.ndarray], path: str, fps: int = 15) -> None:
    """Write frames as an animated GIF."""
    if not frames:
        raise ValueError("no frames to write")
    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=round(1000 / fps),
        loop=0,
        optimize=True,
        format="GIF",
    )
