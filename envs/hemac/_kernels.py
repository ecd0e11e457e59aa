"""Compiled rules of HeMAC Simple Fleet: one implementation of every rule, used by the batched core and, through
it, by the PettingZoo facade (which is the core with one copy).

All state lives in arrays whose first axis is the copy. Each function here works on one copy ``i``; the batched
entry points loop over copies. Randomness comes only from each copy's own generator, a 64-bit SplitMix state in
``rng[i]``, so a copy's episode depends only on its seed and never on other copies or on global generators.

Frames: everything is simulated in the world frame (x east, y up, origin bottom-left; envs/hemac/SPEC.md section 2).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# ---- parameter vector layout (filled by core.pack_params) ----
P_W, P_H, P_DT, P_MAXC = 0, 1, 2, 3
P_OBS_SPEED, P_OBS_TURN, P_OBS_HALF_FOV, P_OBS_RANGE, P_OBS_HALF = 4, 5, 6, 7, 8
P_T_SPEED, P_T_HALF, P_T_NOISE = 9, 10, 11
P_D_THRUST, P_D_MAXCHG, P_D_SIZE, P_D_CAPT, P_D_DRAG, P_D_WIND, P_D_LAG = 12, 13, 14, 15, 16, 17, 18
P_CHG_DIST, P_CHG_RATE, P_CAPT_RECHG, P_BASE_HALF = 19, 20, 21, 22
P_R_CAPT, P_R_MAP, P_R_AREA, P_R_OBST = 23, 24, 25, 26
P_CLIP, P_RCAP, P_COMM = 27, 28, 29
P_MIN_OB, P_MAX_OB, P_OB_MIN_SIZE, P_OB_MAX_SIZE = 30, 31, 32, 33
P_CX, P_CY = 34, 35
N_PARAMS = 36

# ---- end reasons (bit mask) ----
END_DRONE_OUT_OF_MAP = 1
END_DRONE_OUT_OF_SEARCH_AREA = 2
END_DRONE_OBSTACLE = 4
END_OBSERVER_OUT_OF_MAP = 8
END_TIME_LIMIT = 16

TWO_PI = 2.0 * math.pi
MAX_SPAWN_TRIES = 10_000
MAX_TARGET_TRIES = 1_000

_jit = nb.njit(cache=True, nogil=True, fastmath=False)


# ---------------------------------------------------------------- randomness
@_jit
def _u64(rng, i):
    """SplitMix64 step of copy i's generator."""
    s = rng[i] + np.uint64(0x9E3779B97F4A7C15)
    rng[i] = s
    z = s
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@_jit
def uniform(rng, i):
    """Uniform float in [0, 1) with 53 random bits."""
    return float(_u64(rng, i) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@_jit
def normal(rng, i, std):
    """Gaussian N(0, std) by Box-Muller (one draw uses two uniforms)."""
    u1 = 1.0 - uniform(rng, i)  # (0, 1]
    u2 = uniform(rng, i)
    return std * math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * u2)


@_jit
def integers(rng, i, lo, hi):
    """Uniform integer in [lo, hi] inclusive."""
    return lo + int(uniform(rng, i) * (hi - lo + 1))


@_jit
def seed_state(seed):
    """Scramble a user seed into a generator state (so seeds 0, 1, 2 give unrelated streams)."""
    z = np.uint64(seed) + np.uint64(0x632BE59BD9B4E019)
    z = (z ^ (z >> np.uint64(33))) * np.uint64(0xFF51AFD7ED558CCD)
    z = (z ^ (z >> np.uint64(33))) * np.uint64(0xC4CEB9FE1A85EC53)
    return z ^ (z >> np.uint64(33))


# ---------------------------------------------------------------- geometry
@_jit
def in_polygon(poly, x, y):
    """Crossing-number test: True when (x, y) is inside the polygon (vertices (V, 2))."""
    inside = False
    n = poly.shape[0]
    j = n - 1
    for k in range(n):
        xi, yi = poly[k, 0], poly[k, 1]
        xj, yj = poly[j, 0], poly[j, 1]
        if (yi > y) != (yj > y):
            xc = xi + (y - yi) * (xj - xi) / (yj - yi)
            if x < xc:
                inside = not inside
        j = k
    return inside


@_jit
def rects_overlap(ax0, ay0, ax1, ay1, bx0, by0, bx1, by1):
    """Open-interior overlap of two axis-aligned rects (touching edges do not overlap)."""
    return ax0 < bx1 and bx0 < ax1 and ay0 < by1 and by0 < ay1


@_jit
def segment_hits_rect(x0, y0, x1, y1, rx0, ry0, rx1, ry1):
    """True when the segment crosses or lies inside the closed rect (Liang-Barsky clipping)."""
    t0 = 0.0
    t1 = 1.0
    dx = x1 - x0
    dy = y1 - y0
    for k in range(4):
        if k == 0:
            p, q = -dx, x0 - rx0
        elif k == 1:
            p, q = dx, rx1 - x0
        elif k == 2:
            p, q = -dy, y0 - ry0
        else:
            p, q = dy, ry1 - y0
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                if r > t1:
                    return False
                if r > t0:
                    t0 = r
            else:
                if r < t0:
                    return False
                if r < t1:
                    t1 = r
    return True


@_jit
def dist_point_rect(px, py, rx0, ry0, rx1, ry1):
    """Distance from a point to the closest point of a rect (0 inside)."""
    dx = max(rx0 - px, 0.0, px - rx1)
    dy = max(ry0 - py, 0.0, py - ry1)
    return math.sqrt(dx * dx + dy * dy)


@_jit
def halfplane_segment_dist(px, py, ax, ay, bx, by, direction):
    """Distance from P to the part of segment AB inside one half-plane through P.

    direction 0: x >= px (east), 1: y >= py (north), 2: x <= px (west), 3: y <= py (south).
    Returns inf when no part of the segment lies in the half-plane.
    """
    if direction == 0:
        ca, cb, c = ax, bx, px
        sign = 1.0
    elif direction == 1:
        ca, cb, c = ay, by, py
        sign = 1.0
    elif direction == 2:
        ca, cb, c = ax, bx, px
        sign = -1.0
    else:
        ca, cb, c = ay, by, py
        sign = -1.0
    # keep t in [0, 1] where sign * (ca + t (cb - ca) - c) >= 0
    fa = sign * (ca - c)
    fb = sign * (cb - c)
    lo = 0.0
    hi = 1.0
    if fa < 0.0 and fb < 0.0:
        return math.inf
    if fa < 0.0:
        lo = fa / (fa - fb)
    elif fb < 0.0:
        hi = fa / (fa - fb)
    dx = bx - ax
    dy = by - ay
    ll = dx * dx + dy * dy
    t = 0.0 if ll == 0.0 else ((px - ax) * dx + (py - ay) * dy) / ll
    t = min(max(t, lo), hi)
    qx = ax + t * dx - px
    qy = ay + t * dy - py
    return math.sqrt(qx * qx + qy * qy)


# ---------------------------------------------------------------- placement (reset)
@_jit
def sample_in_polygon(rng, i, poly, bbox):
    """Uniform point in the polygon by rejection in its bounding box."""
    for _ in range(MAX_SPAWN_TRIES):
        x = bbox[0] + uniform(rng, i) * (bbox[2] - bbox[0])
        y = bbox[1] + uniform(rng, i) * (bbox[3] - bbox[1])
        if in_polygon(poly, x, y):
            return x, y
    return 0.5 * (bbox[0] + bbox[2]), 0.5 * (bbox[1] + bbox[3])


@_jit
def rect_hits_roads(x0, y0, x1, y1, roads):
    for k in range(roads.shape[0]):
        if segment_hits_rect(roads[k, 0], roads[k, 1], roads[k, 2], roads[k, 3], x0, y0, x1, y1):
            return True
    return False


@_jit
def spawn_target(rng, i, t, tgt_pos, prm, poly):
    """Reference 'random' spawn: integer x, y in [15, W-15) and [15, H-15), x shifted by +8, kept when inside
    the search polygon (SPEC.md section 8). Obstacles are not avoided (a quirk kept from the reference)."""
    w = int(prm[P_W])
    h = int(prm[P_H])
    x = 0.0
    y = 0.0
    for _ in range(MAX_TARGET_TRIES):
        x = float(integers(rng, i, 15, w - 16) + 8)
        y = float(integers(rng, i, 15, h - 16))
        if in_polygon(poly, x, y):
            tgt_pos[i, t, 0] = x
            tgt_pos[i, t, 1] = y
            return
    tgt_pos[i, t, 0] = prm[P_CX]
    tgt_pos[i, t, 1] = prm[P_CY]


@_jit
def reset_copy(
    i,
    rng,
    prm,
    poly,
    bbox,
    roads,
    base,
    obst,
    n_obst,
    obs_pos,
    obs_head,
    obs_est,
    obs_has_est,
    drn_pos,
    drn_vel,
    drn_acc,
    drn_charge,
    drn_charging,
    tgt_pos,
    tgt_head,
    comm,
    frame,
):
    """Start a new episode in copy i, drawing everything from the copy's generator in a fixed order:
    base, obstacles, observers, drones, targets (SPEC.md sections 5, 6, 8, 11)."""
    bh = prm[P_BASE_HALF]
    # Base: centre uniform in the search area, redrawn while its rect crosses a road.
    for _ in range(MAX_SPAWN_TRIES):
        cx, cy = sample_in_polygon(rng, i, poly, bbox)
        if not rect_hits_roads(cx - bh, cy - bh, cx + bh, cy + bh, roads):
            break
    base[i, 0] = cx
    base[i, 1] = cy
    # Obstacles: count uniform in [min, max] inclusive; sides uniform integers; centre redrawn while the rect
    # overlaps the base or a road.
    n = integers(rng, i, int(prm[P_MIN_OB]), int(prm[P_MAX_OB])) if prm[P_MAX_OB] > 0 else 0
    n_obst[i] = n
    for k in range(n):
        ow = float(integers(rng, i, int(prm[P_OB_MIN_SIZE]), int(prm[P_OB_MAX_SIZE])))
        oh = float(integers(rng, i, int(prm[P_OB_MIN_SIZE]), int(prm[P_OB_MAX_SIZE])))
        for _ in range(MAX_SPAWN_TRIES):
            ox, oy = sample_in_polygon(rng, i, poly, bbox)
            x0, y0, x1, y1 = ox - ow / 2, oy - oh / 2, ox + ow / 2, oy + oh / 2
            if not rects_overlap(x0, y0, x1, y1, cx - bh, cy - bh, cx + bh, cy + bh) and not rect_hits_roads(
                x0, y0, x1, y1, roads
            ):
                break
        obst[i, k, 0] = x0
        obst[i, k, 1] = y0
        obst[i, k, 2] = x1
        obst[i, k, 3] = y1
    # Observers: centre uniform in the search area, 24x24 rect not overlapping agents already placed.
    n_o = obs_pos.shape[1]
    n_d = drn_pos.shape[1]
    oh2 = prm[P_OBS_HALF]
    ds = prm[P_D_SIZE]
    for o in range(n_o):
        for _ in range(MAX_SPAWN_TRIES):
            x, y = sample_in_polygon(rng, i, poly, bbox)
            ok = True
            for q in range(o):
                if rects_overlap(
                    x - oh2, y - oh2, x + oh2, y + oh2,
                    obs_pos[i, q, 0] - oh2, obs_pos[i, q, 1] - oh2, obs_pos[i, q, 0] + oh2, obs_pos[i, q, 1] + oh2,
                ):  # fmt: skip
                    ok = False
                    break
            if ok:
                break
        obs_pos[i, o, 0] = x
        obs_pos[i, o, 1] = y
        # Decision (SPEC.md section 13): the heading is drawn at every reset instead of carried over.
        obs_head[i, o] = uniform(rng, i) * TWO_PI
        obs_has_est[i, o] = False
        obs_est[i, o, 0] = 0.0
        obs_est[i, o, 1] = 0.0
    # Drones: the sampled point is the top-left corner of the body rect [x, x+s] x [y-s, y]; redrawn while the
    # rect touches an obstacle or another agent's rect.
    for d in range(n_d):
        for _ in range(MAX_SPAWN_TRIES):
            x, y = sample_in_polygon(rng, i, poly, bbox)
            ok = True
            for k in range(n):
                if rects_overlap(x, y - ds, x + ds, y, obst[i, k, 0], obst[i, k, 1], obst[i, k, 2], obst[i, k, 3]):
                    ok = False
                    break
            if ok:
                for q in range(n_o):
                    if rects_overlap(
                        x, y - ds, x + ds, y,
                        obs_pos[i, q, 0] - oh2, obs_pos[i, q, 1] - oh2, obs_pos[i, q, 0] + oh2, obs_pos[i, q, 1] + oh2,
                    ):  # fmt: skip
                        ok = False
                        break
            if ok:
                for q in range(d):
                    if rects_overlap(
                        x, y - ds, x + ds, y, drn_pos[i, q, 0], drn_pos[i, q, 1] - ds, drn_pos[i, q, 0] + ds,
                        drn_pos[i, q, 1],
                    ):  # fmt: skip
                        ok = False
                        break
            if ok:
                break
        drn_pos[i, d, 0] = x
        drn_pos[i, d, 1] = y
        # Decision (SPEC.md section 13): velocity and acceleration start at zero in every episode.
        drn_vel[i, d, 0] = 0.0
        drn_vel[i, d, 1] = 0.0
        drn_acc[i, d, 0] = 0.0
        drn_acc[i, d, 1] = 0.0
        drn_charge[i, d] = prm[P_D_MAXCHG]
        drn_charging[i, d] = False
    for t in range(tgt_pos.shape[1]):
        spawn_target(rng, i, t, tgt_pos, prm, poly)
        # Decision (SPEC.md section 13): drawn per episode (the reference draws it once per env).
        tgt_head[i, t] = uniform(rng, i) * TWO_PI
    comm[i, 0] = prm[P_CX]
    comm[i, 1] = prm[P_CY]
    frame[i] = 0


# ---------------------------------------------------------------- dynamics
@_jit
def move_targets(i, rng, prm, poly, bbox, obst, n_obst, tgt_pos, tgt_head):
    """One move of every target (done after each agent's turn, SPEC.md section 4 and 8)."""
    step = prm[P_T_SPEED] * prm[P_DT]
    th = prm[P_T_HALF]
    for t in range(tgt_pos.shape[1]):
        h = tgt_head[i, t] + normal(rng, i, prm[P_T_NOISE])
        nx = tgt_pos[i, t, 0] + step * math.cos(h)
        ny = tgt_pos[i, t, 1] + step * math.sin(h)
        blocked = not in_polygon(poly, nx, ny)
        if not blocked:
            for k in range(n_obst[i]):
                if rects_overlap(nx - th, ny - th, nx + th, ny + th, obst[i, k, 0], obst[i, k, 1], obst[i, k, 2],
                                 obst[i, k, 3]):  # fmt: skip
                    blocked = True
                    break
        if blocked:
            # The target stays and turns +90 degrees.
            h += 0.5 * math.pi
        else:
            # Bounce on the search area's bounding box (rarely fires: the polygon test usually blocks first).
            if nx < bbox[0] or nx > bbox[2]:
                h = math.pi - h
                nx = min(max(nx, bbox[0]), bbox[2])
            if ny < bbox[1] or ny > bbox[3]:
                h = -h
                ny = min(max(ny, bbox[1]), bbox[3])
            tgt_pos[i, t, 0] = nx
            tgt_pos[i, t, 1] = ny
        tgt_head[i, t] = h % TWO_PI


@_jit
def perceive(i, o, prm, obs_pos, obs_head, tgt_pos, obs_est, obs_has_est):
    """Observer camera: the nearest target at distance < range within ±hfov/2 of the heading.

    The reference tests the target rect's top-left pixel (render frame) against the observer's centre, an offset
    of (-size/2, +size/2) in the world frame that is kept here. A detection stores the target's true position
    as the observer's estimate, which is kept until overwritten (SPEC.md section 7). Returns the target index or -1.
    """
    ox = obs_pos[i, o, 0]
    oy = obs_pos[i, o, 1]
    best = -1
    best_d = prm[P_OBS_RANGE]
    th = prm[P_T_HALF]
    for t in range(tgt_pos.shape[1]):
        dx = tgt_pos[i, t, 0] - th - ox
        dy = tgt_pos[i, t, 1] + th - oy
        dist = math.sqrt(dx * dx + dy * dy)
        if dist < best_d:
            bearing = math.atan2(dy, dx) - obs_head[i, o]
            bearing = (bearing + math.pi) % TWO_PI - math.pi
            if abs(bearing) <= prm[P_OBS_HALF_FOV]:
                best = t
                best_d = dist
    if best >= 0:
        obs_est[i, o, 0] = tgt_pos[i, best, 0]
        obs_est[i, o, 1] = tgt_pos[i, best, 1]
        obs_has_est[i, o] = True
    return best


@_jit
def drone_fly(i, d, rng, prm, ux, uy, drn_pos, drn_vel, drn_acc):
    """Second-order drone kinematics for one step (SPEC.md section 6)."""
    dt = prm[P_DT]
    drag = prm[P_D_DRAG]
    vx = drn_vel[i, d, 0]
    vy = drn_vel[i, d, 1]
    ax = (ux - vx) / dt + drag * ux * abs(ux)
    ay = (uy - vy) / dt + drag * uy * abs(uy)
    thrust = prm[P_D_THRUST]
    norm = math.sqrt(ax * ax + ay * ay)
    if norm > thrust:
        ax = ax * thrust / norm
        # Reference quirk kept: y is rescaled with the norm of the already-rescaled x, so |a| may exceed thrust.
        norm2 = math.sqrt(ax * ax + ay * ay)
        ay = ay * thrust / norm2
    ax -= drag * vx * abs(vx) + normal(rng, i, prm[P_D_WIND])
    ay -= drag * vy * abs(vy) + normal(rng, i, prm[P_D_WIND])
    lag = prm[P_D_LAG]
    ax = lag * ax + (1.0 - lag) * drn_acc[i, d, 0]
    ay = lag * ay + (1.0 - lag) * drn_acc[i, d, 1]
    drn_acc[i, d, 0] = ax
    drn_acc[i, d, 1] = ay
    drn_pos[i, d, 0] += vx * dt + 0.5 * ax * dt * dt
    drn_pos[i, d, 1] += vy * dt + 0.5 * ay * dt * dt
    drn_vel[i, d, 0] = vx + ax * dt
    drn_vel[i, d, 1] = vy + ay * dt


@_jit
def step_copy(
    i,
    obs_act,
    drn_act,
    rng,
    prm,
    poly,
    bbox,
    obst,
    n_obst,
    base,
    obs_pos,
    obs_head,
    obs_est,
    obs_has_est,
    drn_pos,
    drn_vel,
    drn_acc,
    drn_charge,
    drn_charging,
    tgt_pos,
    tgt_head,
    comm,
    frame,
    rewards,
    captures,
):
    """One cycle of copy i: observers act, then drones, each followed by a move of every target; then the
    end-of-cycle termination, truncation and team reward (SPEC.md section 4). Returns the end-reason bit mask."""
    n_o = obs_pos.shape[1]
    n_d = drn_pos.shape[1]
    n_a = n_o + n_d
    for a in range(n_a):
        rewards[i, a] = 0.0
    for d in range(n_d):
        captures[i, d] = 0
    reason = 0
    team_captures = 0
    w = prm[P_W]
    h = prm[P_H]
    # ---- observers
    half = prm[P_OBS_HALF]
    for o in range(n_o):
        # The observer observes before it acts (AEC last()), which refreshes its estimate.
        perceive(i, o, prm, obs_pos, obs_head, tgt_pos, obs_est, obs_has_est)
        a = obs_act[i, o]
        head = obs_head[i, o]
        if a == 0:
            head -= prm[P_OBS_TURN]
        elif a == 1:
            head += prm[P_OBS_TURN]
        head = head % TWO_PI
        obs_head[i, o] = head
        step = prm[P_OBS_SPEED] * prm[P_DT]
        nx = obs_pos[i, o, 0] + step * math.cos(head)
        ny = obs_pos[i, o, 1] + step * math.sin(head)
        if nx - half < 0.0 or nx + half > w or ny - half < 0.0 or ny + half > h:
            # The move is refused and the observer is out of bounds: penalty and termination.
            rewards[i, o] += prm[P_R_MAP]
            reason |= END_OBSERVER_OUT_OF_MAP
        else:
            obs_pos[i, o, 0] = nx
            obs_pos[i, o, 1] = ny
        if obs_has_est[i, o]:
            # Broadcast into the single shared slot; the last writer of the cycle wins (SPEC.md section 7).
            send = n_obst[i] == 0  # no obstacles: infinite range
            if not send:
                for k in range(n_obst[i]):
                    ocx = 0.5 * (obst[i, k, 0] + obst[i, k, 2])
                    ocy = 0.5 * (obst[i, k, 1] + obst[i, k, 3])
                    if math.hypot(obs_pos[i, o, 0] - ocx, obs_pos[i, o, 1] - ocy) <= prm[P_COMM]:
                        send = True
                        break
            if send:
                comm[i, 0] = obs_est[i, o, 0]
                comm[i, 1] = obs_est[i, o, 1]
        move_targets(i, rng, prm, poly, bbox, obst, n_obst, tgt_pos, tgt_head)
    # ---- drones
    ds = prm[P_D_SIZE]
    bh = prm[P_BASE_HALF]
    maxc = prm[P_D_MAXCHG]
    for d in range(n_d):
        ag = n_o + d
        ux = drn_act[i, d, 0]
        uy = drn_act[i, d, 1]
        wants_charge = drn_act[i, d, 2] > 0.0
        px = drn_pos[i, d, 0]
        py = drn_pos[i, d, 1]
        at_base = (
            dist_point_rect(px, py, base[i, 0] - bh, base[i, 1] - bh, base[i, 0] + bh, base[i, 1] + bh)
            < prm[P_CHG_DIST]
        )
        if wants_charge and at_base:
            # Charging: +rate, no move and no drain this step.
            drn_charging[i, d] = True
            drn_charge[i, d] = min(drn_charge[i, d] + prm[P_CHG_RATE], maxc)
        else:
            drn_charging[i, d] = False
            if drn_charge[i, d] > 0.0:
                drone_fly(i, d, rng, prm, ux, uy, drn_pos, drn_vel, drn_acc)
                drn_charge[i, d] = max(drn_charge[i, d] - 1.0, 0.0)
            # At zero charge the drone is frozen: no move, no drain, no penalty (SPEC.md section 6).
        move_targets(i, rng, prm, poly, bbox, obst, n_obst, tgt_pos, tgt_head)
        px = drn_pos[i, d, 0]
        py = drn_pos[i, d, 1]
        if px < 0.0 or px + ds > w or py - ds < 0.0 or py > h:
            rewards[i, ag] += prm[P_R_MAP]
            reason |= END_DRONE_OUT_OF_MAP
        elif not in_polygon(poly, px, py):
            rewards[i, ag] += prm[P_R_AREA]
            reason |= END_DRONE_OUT_OF_SEARCH_AREA
        for k in range(n_obst[i]):
            if rects_overlap(px, py - ds, px + ds, py, obst[i, k, 0], obst[i, k, 1], obst[i, k, 2], obst[i, k, 3]):
                rewards[i, ag] += prm[P_R_OBST]
                reason |= END_DRONE_OBSTACLE
        r = prm[P_D_CAPT]
        for t in range(tgt_pos.shape[1]):
            dx = tgt_pos[i, t, 0] - px
            dy = tgt_pos[i, t, 1] - py
            if dx * dx + dy * dy < r * r:
                team_captures += 1
                captures[i, d] += 1
                if prm[P_CAPT_RECHG] > 0.0:
                    drn_charge[i, d] = min(drn_charge[i, d] + prm[P_CAPT_RECHG], maxc)
                # The target respawns at once; the broadcast slot and the estimates are left stale.
                spawn_target(rng, i, t, tgt_pos, prm, poly)
    # ---- end of cycle
    if reason == 0:
        frame[i] += 1
        if frame[i] >= int(prm[P_MAXC]):
            reason = END_TIME_LIMIT
    bonus = prm[P_R_CAPT] * team_captures
    for a in range(n_a):
        rewards[i, a] += bonus
    return reason


@_jit
def observe_copy(
    i, prm, poly, obst, n_obst, base, obs_pos, obs_head, obs_est, obs_has_est, drn_pos, drn_charge, tgt_pos, comm,
    out_o, out_d, seen,
):  # fmt: skip
    """Write the observations of copy i (SPEC.md sections 5 and 6). Observers perceive here too, as the reference's
    observe() does, so their estimate reflects the state after the cycle."""
    n_o = obs_pos.shape[1]
    n_d = drn_pos.shape[1]
    for o in range(n_o):
        t = perceive(i, o, prm, obs_pos, obs_head, tgt_pos, obs_est, obs_has_est)
        seen[i, o] = t
        if t >= 0:
            out_o[i, o, 0] = 1000.0
            out_o[i, o, 1] = tgt_pos[i, t, 0]
            out_o[i, o, 2] = tgt_pos[i, t, 1]
        else:
            out_o[i, o, 0] = -1000.0
            out_o[i, o, 1] = 0.0
            out_o[i, o, 2] = 0.0
        out_o[i, o, 3] = obs_head[i, o]
        out_o[i, o, 4] = obs_pos[i, o, 0]
        out_o[i, o, 5] = obs_pos[i, o, 1]
        for k in range(6, 11):
            out_o[i, o, k] = 0.0
    clip = prm[P_CLIP]
    cap = prm[P_RCAP]
    maxc = prm[P_D_MAXCHG]
    nv = poly.shape[0]
    for d in range(n_d):
        px = drn_pos[i, d, 0]
        py = drn_pos[i, d, 1]
        out_d[i, d, 0] = min(max(comm[i, 0] - px, -clip), clip)
        out_d[i, d, 1] = min(max(comm[i, 1] - py, -clip), clip)
        out_d[i, d, 2] = drn_charge[i, d] / maxc
        out_d[i, d, 3] = min(max(base[i, 0] - px, -clip), clip)
        out_d[i, d, 4] = min(max(base[i, 1] - py, -clip), clip)
        for direction in range(4):
            best = cap
            for k in range(nv):
                k2 = (k + 1) % nv
                dd = halfplane_segment_dist(px, py, poly[k, 0], poly[k, 1], poly[k2, 0], poly[k2, 1], direction)
                best = min(best, dd)
            for k in range(n_obst[i]):
                x0, y0, x1, y1 = obst[i, k, 0], obst[i, k, 1], obst[i, k, 2], obst[i, k, 3]
                best = min(best, halfplane_segment_dist(px, py, x0, y0, x1, y0, direction))
                best = min(best, halfplane_segment_dist(px, py, x1, y0, x1, y1, direction))
                best = min(best, halfplane_segment_dist(px, py, x1, y1, x0, y1, direction))
                best = min(best, halfplane_segment_dist(px, py, x0, y1, x0, y0, direction))
            out_d[i, d, 5 + direction] = best
        for q in range(n_d):
            # Raw offsets to every drone in agent order, itself included (always 0, 0).
            out_d[i, d, 9 + 2 * q] = drn_pos[i, q, 0] - px
            out_d[i, d, 10 + 2 * q] = drn_pos[i, q, 1] - py


# ---------------------------------------------------------------- batched entry points
@_jit
def reset_many(
    mask, seeds, use_seeds, rng, prm, poly, bbox, roads, base, obst, n_obst, obs_pos, obs_head, obs_est,
    obs_has_est, drn_pos, drn_vel, drn_acc, drn_charge, drn_charging, tgt_pos, tgt_head, comm, frame,
    out_o, out_d, seen,
):  # fmt: skip
    """Reset the copies where mask is set (re-seeding those where use_seeds is set) and observe them."""
    for i in range(mask.shape[0]):
        if not mask[i]:
            continue
        if use_seeds[i]:
            rng[i] = seed_state(seeds[i])
        reset_copy(
            i, rng, prm, poly, bbox, roads, base, obst, n_obst, obs_pos, obs_head, obs_est, obs_has_est,
            drn_pos, drn_vel, drn_acc, drn_charge, drn_charging, tgt_pos, tgt_head, comm, frame,
        )  # fmt: skip
        observe_copy(
            i, prm, poly, obst, n_obst, base, obs_pos, obs_head, obs_est, obs_has_est, drn_pos, drn_charge,
            tgt_pos, comm, out_o, out_d, seen,
        )  # fmt: skip


@_jit
def step_many(
    obs_act, drn_act, auto_reset, rng, prm, poly, bbox, roads, base, obst, n_obst, obs_pos, obs_head, obs_est,
    obs_has_est, drn_pos, drn_vel, drn_acc, drn_charge, drn_charging, tgt_pos, tgt_head, comm, frame,
    rewards, captures, reasons, out_o, out_d, seen, final_o, final_d, lengths,
):  # fmt: skip
    """Step every copy one cycle. Copies whose episode ended keep their last observation in final_o/final_d
    and, with auto_reset, start a new episode from their own generator (the next episode of the same stream)."""
    for i in range(obs_act.shape[0]):
        reason = step_copy(
            i, obs_act, drn_act, rng, prm, poly, bbox, obst, n_obst, base, obs_pos, obs_head, obs_est,
            obs_has_est, drn_pos, drn_vel, drn_acc, drn_charge, drn_charging, tgt_pos, tgt_head, comm, frame,
            rewards, captures,
        )  # fmt: skip
        reasons[i] = reason
        observe_copy(
            i, prm, poly, obst, n_obst, base, obs_pos, obs_head, obs_est, obs_has_est, drn_pos, drn_charge,
            tgt_pos, comm, out_o, out_d, seen,
        )  # fmt: skip
        if reason != 0:
            # frame counts non-terminal cycles; the terminating cycle is a cycle of the episode too.
            lengths[i] = frame[i] if reason == END_TIME_LIMIT else frame[i] + 1
            final_o[i] = out_o[i]
            final_d[i] = out_d[i]
            if auto_reset:
                reset_copy(
                    i, rng, prm, poly, bbox, roads, base, obst, n_obst, obs_pos, obs_head, obs_est, obs_has_est,
                    drn_pos, drn_vel, drn_acc, drn_charge, drn_charging, tgt_pos, tgt_head, comm, frame,
                )  # fmt: skip
                observe_copy(
                    i, prm, poly, obst, n_obst, base, obs_pos, obs_head, obs_est, obs_has_est, drn_pos, drn_charge,
                    tgt_pos, comm, out_o, out_d, seen,
                )  # fmt: skip
        else:
            lengths[i] = 0
