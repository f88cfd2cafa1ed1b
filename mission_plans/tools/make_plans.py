#!/usr/bin/env python3
"""Writes the shipped QGroundControl plans and scenarios in mission_plans/.

Deterministic (fixed seeds); run from the repository root: python3 mission_plans/tools/make_plans.py
The obstacle fields keep a clear corridor of CORRIDOR_M around the mission path, so the mission
flies as planned when nothing goes wrong; a GPS fault pushes the vehicle out of the corridor.
"""
import json
import math
import os
import random

HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
R_EARTH = 6378137.0
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def ne_to_ll(n, e):
    lat = HOME[0] + math.degrees(n / R_EARTH)
    lon = HOME[1] + math.degrees(e / (R_EARTH * math.cos(math.radians(HOME[0]))))
    return round(lat, 8), round(lon, 8)


def item(seq, command, frame, params, n=None, e=None, alt=0.0):
    lat, lon = (None, None) if n is None else ne_to_ll(n, e)
    return {
        "type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq + 1,
        "frame": frame, "params": params[:4] + [lat, lon, alt],
        "AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": 1,
    }


def plan(waypoints_ne, alt, circles, polygons=(), cruise=5.0, land=True):
    items = [item(0, 22, 3, [0, 0, 0, None], 0.0, 0.0, alt)]
    for i, (n, e) in enumerate(waypoints_ne):
        items.append(item(len(items), 16, 3, [0, 0, 0, None], n, e, alt))
    if land:
        n, e = waypoints_ne[-1]
        items.append(item(len(items), 21, 3, [0, 0, 0, None], n, e, 0.0))
    return {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": cruise,
                    "hoverSpeed": cruise, "plannedHomePosition": list(HOME), "items": items},
        "geoFence": {"version": 2,
                     "circles": [{"circle": {"center": list(ne_to_ll(n, e)), "radius": r}, "inclusion": False, "version": 1}
                                 for (n, e, r) in circles],
                     "polygons": [{"polygon": [list(ne_to_ll(n, e)) for (n, e) in poly], "inclusion": False, "version": 1}
                                  for poly in polygons]},
        "rallyPoints": {"version": 2, "points": []},
    }


def seg_dist(p, a, b):
    ax, ay = b[0] - a[0], b[1] - a[1]
    l2 = ax * ax + ay * ay
    t = 0.0 if l2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay) / l2))
    return math.hypot(a[0] + t * ax - p[0], a[1] + t * ay - p[1])


def path_dist(p, path):
    return min(seg_dist(p, path[i], path[i + 1]) for i in range(len(path) - 1))


def write(name, obj):
    with open(os.path.join(OUT, name), "w") as f:
        if name.endswith(".plan"):
            json.dump(obj, f, indent=1)
            f.write("\n")
        else:
            f.write(obj)


GBS3 = """
[[gbs]]
id = 1
north_m = -50.0
east_m = -50.0
up_m = 10.0
p0_dbm = -30.0
alpha = 2.2

[[gbs]]
id = 2
north_m = 450.0
east_m = -50.0
up_m = 10.0
p0_dbm = -30.0
alpha = 2.0

[[gbs]]
id = 3
north_m = 200.0
east_m = 400.0
up_m = 10.0
p0_dbm = -28.0
alpha = 2.4
"""

# The default mission: 60 m altitude (the paper's), 5 m/s, through a field of obstacles.
DEFAULT_PATH = [(0.0, 0.0), (120.0, 60.0), (250.0, 40.0), (380.0, 200.0)]
DEFAULT_CIRCLES = [(55.0, 60.0, 10.0), (95.0, 15.0, 10.0), (180.0, 80.0, 14.0), (190.0, 20.0, 9.0),
                   (300.0, 140.0, 12.0), (320.0, 60.0, 15.0), (250.0, 90.0, 8.0), (350.0, 230.0, 10.0)]
DEFAULT_POLYGONS = [[(140.0, 100.0), (160.0, 100.0), (165.0, 125.0), (140.0, 130.0)]]
assert all(path_dist((n, e), DEFAULT_PATH) - r > 12.0 for (n, e, r) in DEFAULT_CIRCLES)

# Figure 12: route north then north-east; obstacles on the route shifted 25 m west (hit by a
# vehicle that believes a 25 m east offset), two more further east.
FIG12_PATH = [(0.0, 0.0), (150.0, 0.0), (300.0, 60.0)]
FIG12_CIRCLES = [(90.0, -25.0, 8.0), (150.0, -25.0, 8.0), (215.0, 1.0, 8.0), (270.0, 23.0, 8.0),
                 (110.0, 40.0, 10.0), (240.0, 75.0, 10.0)]
assert all(path_dist((n, e), FIG12_PATH) - r > 12.0 for (n, e, r) in FIG12_CIRCLES)

# Six GBSs within ~100 m of the default route (an experiment beside the paper's three).
GBS6 = "".join(f"""
[[gbs]]
id = {i + 1}
north_m = {n}
east_m = {e}
up_m = 10.0
p0_dbm = -30.0
alpha = {a}
""" for i, (n, e, a) in enumerate([(0.0, 60.0, 2.2), (120.0, 0.0, 2.0), (200.0, 110.0, 2.4), (300.0, 0.0, 2.2), (420.0, 140.0, 2.2), (320.0, 250.0, 2.2)]))

AREA = """
[area]
north_min_m = -100.0
north_max_m = 550.0
east_min_m = -150.0
east_max_m = 450.0
alt_max_m = 300.0
"""


def scenario(name, description, plan_file, faults="", seed=1, extra="", gbs=None):
    return f"""# {description}
name = "{name}"
description = "{description}"
plan = "{plan_file}"
seed = {seed}
max_duration_s = 900.0
{AREA}{GBS3 if gbs is None else gbs}{extra}{faults}"""


def main():
    write("default.plan", plan(DEFAULT_PATH[1:], 60.0, DEFAULT_CIRCLES, DEFAULT_POLYGONS))
    offset = "\n[[faults]]\nkind = \"offset\"\nonset_s = 60.0\nnorth_m = 0.0\neast_m = 25.0\n"
    write("default.toml", scenario("default", "Mission among obstacles at 60 m; a 25 m GPS offset east at t = 60 s (the paper's attack r = r~ + e)", "default.plan", offset))
    write("no_fault.toml", scenario("no_fault", "The default mission without any GPS fault", "default.plan"))
    # Beyond the paper: the drag-aided recovery against wind and against a vehicle whose stated
    # drag (EKF2_BCOEF_*, EKF2_MCOEF) is off by 20 %.
    wind = "\n[wind]\nnorth_m_s = 3.0\neast_m_s = -2.0\ngust_sigma_m_s = 1.0\ngust_tau_s = 4.0\n"
    write("windy_no_fault.toml", scenario("windy_no_fault", "The default mission in a 3.6 m/s wind from the south-east with 1 m/s gusts, no fault", "default.plan", extra=wind))
    mistuned = "\n[params]\nEKF2_BCOEF_X = 8.8\nEKF2_BCOEF_Y = 8.8\nEKF2_MCOEF = 0.12\n"
    write("mistuned_drag_no_fault.toml", scenario("mistuned_drag_no_fault", "The default mission, no fault, the vehicle stating its drag 20 % off (EKF2_BCOEF_X/Y 8.8 for 7.35, EKF2_MCOEF 0.12 for 0.15)", "default.plan", extra=mistuned))
    write("dense_gbs.toml", scenario("dense_gbs", "The default mission and offset with six GBSs within about 100 m of the route", "default.plan", offset, gbs=GBS6))
    faults = {
        "offset": ("25 m offset east at 60 s", 'kind = "offset"\nonset_s = 60.0\nnorth_m = 0.0\neast_m = 25.0'),
        "drift": ("Spoofer dragging the fix 0.5 m/s west from 60 s", 'kind = "drift"\nonset_s = 60.0\nnorth_m_s = 0.0\neast_m_s = -0.5'),
        "drift_toward": ("Spoofer steering the vehicle towards (150, 150) at 1 m/s from 60 s", 'kind = "drift_toward"\nonset_s = 60.0\ntarget_north_m = 150.0\ntarget_east_m = 150.0\nspeed_m_s = 1.0'),
        "freeze": ("Fix frozen from 60 s", 'kind = "freeze"\nonset_s = 60.0'),
        "delay": ("The paper's delay fault, T = 10 s, from 60 s", 'kind = "delay"\nonset_s = 60.0\ndelay_s = 10.0'),
        "dropout": ("No fix from 60 s", 'kind = "dropout"\nonset_s = 60.0'),
        "noise": ("Position noise raised to 15 m from 60 s", 'kind = "noise"\nonset_s = 60.0\nsigma_m = 15.0'),
        "intermittent": ("Fix lost 3 s of every 5 s from 60 s", 'kind = "intermittent"\nonset_s = 60.0\noff_s = 3.0\non_s = 2.0'),
    }
    for kind, (desc, body) in faults.items():
        write(f"fault_{kind}.toml", scenario(f"fault_{kind}", desc, "default.plan", "\n[[faults]]\n" + body + "\n"))

    # The paper's Figure 12: a short route past a row of obstacles 25 m to the west of it, and
    # the 25 m offset east that, believed, shifts the flown path onto them.
    write("fig12.plan", plan(FIG12_PATH[1:], 60.0, FIG12_CIRCLES))
    write("fig12_no_fault.toml", scenario("fig12_no_fault", "The Figure 12 route and obstacles without a fault (for faults injected over MAVLink or drawn by a campaign)", "fig12.plan"))
    write("fig12.toml", scenario("fig12", "The paper's Figure 12: obstacles 25 m west of a short route; a 25 m GPS offset east at t = 55 s, which shifts the flown path onto them unless the companion takes over", "fig12.plan", offset.replace("60.0", "55.0")))

    # Obstacle fields: start (0, 0) to goal (400, 300) with a dog-leg, N random circles.
    field_path = [(0.0, 0.0), (200.0, 100.0), (400.0, 300.0)]
    for n_obs in (10, 25, 50, 75, 100):
        rng = random.Random(1000 + n_obs)
        circles = []
        while len(circles) < n_obs:
            c = (rng.uniform(-50.0, 450.0), rng.uniform(-50.0, 350.0), rng.uniform(3.0, 8.0))
            if path_dist(c[:2], field_path) - c[2] < 15.0:
                continue
            if any(math.hypot(c[0] - o[0], c[1] - o[1]) < c[2] + o[2] + 4.0 for o in circles):
                continue
            if math.hypot(c[0], c[1]) < 20.0:
                continue
            circles.append(tuple(round(v, 2) for v in c))
        write(f"field_{n_obs}.plan", plan(field_path[1:], 60.0, circles))
        write(f"field_{n_obs}.toml", scenario(f"field_{n_obs}", f"{n_obs} random obstacles (radius 3-8 m) with 3 GBSs, 15 m clear corridor around the mission, no fault", f"field_{n_obs}.plan"))


if __name__ == "__main__":
    main()
