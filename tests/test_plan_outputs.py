"""Issue 12: a saved plan redrawn, animated and exported - checked against the plan JSON and an
independent re-simulation (tests/reference.py's model and footprints, scipy's RK45)."""
import csv
import json
import math

import numpy as np
import pytest
from PIL import Image
from scipy.integrate import solve_ivp

import reference as ref
from conftest import REPO
import rtplan
from rtplan import runner
from rtplan.animate import Animator, animate, sample_times
from rtplan.cli import main
from rtplan.export import csv_header
from rtplan.planfile import read_plan

TINY = REPO / "rtplan" / "data" / "tiny.toml"
SMALL = {"nodes": 6, "refine_nodes": [8], "kg": 2}


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """(scenario, plan file, plan document) of the tiny case, planned through the Python API."""
    sc = rtplan.load_scenario(TINY)
    res = rtplan.plan(sc, planner=SMALL)
    assert res.status == "ok"
    doc = rtplan.plan_document(res)
    p = tmp_path_factory.mktemp("plan") / "plan.json"
    p.write_text(json.dumps(doc))
    return sc, p, doc


def _reference_states(sc, tr, times):
    """The plan's first-order-hold controls integrated from the scenario's start, independently."""
    v = sc.vehicle
    t, u1, u2 = (np.asarray(tr[k], float) for k in ("t", "speed", "steer_command"))
    f = lambda tt, s: ref.rhs(s, np.interp(tt, t, u1), np.interp(tt, t, u2), v.d0, v.tau, v.a, v.d)
    sol = solve_ivp(f, (0, t[-1]), sc.start, method="RK45", rtol=1e-11, atol=1e-11, t_eval=times, max_step=0.02)
    return sol.y.T


def test_api_plan_applies_planner_entries_like_the_file(saved):
    sc, _, doc = saved
    import copy
    d = copy.deepcopy(sc.source)
    d["planner"] = SMALL
    direct = runner.plan_document(runner.plan(rtplan.load_scenario(d)))
    assert direct["trajectory"] == doc["trajectory"]
    with pytest.raises(rtplan.ScenarioError, match=r"^planner.nodes: must lie in \[4, 200\], got 1$"):
        rtplan.plan(sc, planner={"nodes": 1})


def test_gif_has_one_frame_per_instant_and_bodies_where_the_plan_puts_them(saved, tmp_path):
    sc, path, doc = saved
    pl = read_plan(path)
    fps = 4.0
    times = sample_times(pl.t[-1], fps)
    assert times[0] == 0 and times[-1] == pl.t[-1] and np.allclose(np.diff(times)[:-1], 1 / fps)
    out = tmp_path / "a.gif"
    assert animate(sc, pl, out, fps=fps) == len(times)
    gif = Image.open(out)
    assert gif.n_frames == len(times)
    assert gif.info["duration"] == 250
    S = _reference_states(sc, doc["trajectory"], times)
    last = np.array([doc["trajectory"][k][-1] for k in ("x", "y", "steer", "heading")]
                    + [a[-1] for a in doc["trajectory"]["articulation"]])
    assert np.allclose(S[-1], last, atol=1e-6)                  # the reference ends on the plan's last node
    v = sc.vehicle
    an = Animator(sc, pl, times)
    try:
        for k in range(len(times)):
            an.draw(k)
            want = ref.footprints(S[k], v.a, v.d, v.back, v.front, v.width)
            for b, body in enumerate(an.bodies):
                assert np.allclose(body.get_xy()[:4], want[b], atol=1e-5), (k, b)
        # in the written GIF: the truck's centre is the truck's colour in the last frame and blank
        # (background) in the first, where the truck has not got there yet
        centre = ref.footprints(S[-1], v.a, v.d, v.back, v.front, v.width)[0].mean(axis=0)
        col, row = np.round(an.pixel(centre)[0]).astype(int)
    finally:
        an.close()
    gif.seek(len(times) - 1)
    r, g, b = gif.convert("RGB").getpixel((int(col), int(row)))
    assert b > r + 40 and b > 150                                   # tab:blue at half alpha on white
    gif.seek(0)
    assert min(gif.convert("RGB").getpixel((int(col), int(row)))) > 235


def test_png_frame_and_plot_commands(saved, tmp_path, capsys):
    _, path, _ = saved
    assert main(["animate", str(TINY), str(path), "-o", str(tmp_path / "f.png"), "--at", "3"]) == 0
    assert "frame at t = 3.00 s" in capsys.readouterr().err
    assert Image.open(tmp_path / "f.png").size == (960, 432)
    assert main(["plot", str(TINY), str(path), "-o", str(tmp_path / "p.png")]) == 0
    assert Image.open(tmp_path / "p.png").format == "PNG"


def test_csv_export_round_trips(saved, tmp_path):
    _, path, doc = saved
    out = tmp_path / "o.csv"
    assert main(["export", str(path), "--csv", str(out)]) == 0
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "x", "y", "heading", "steer", "articulation_1", "speed", "steer_command"]
    assert rows[0] == csv_header(1)
    tr = doc["trajectory"]
    cols = {name: [float(r[i]) for r in rows[1:]] for i, name in enumerate(rows[0])}
    assert len(rows) - 1 == len(tr["t"])
    for k in ("t", "x", "y", "heading", "steer", "speed", "steer_command"):
        assert cols[k] == tr[k], k                                    # bit for bit
    assert cols["articulation_1"] == tr["articulation"][0]


def test_path_export_round_trips(saved, tmp_path):
    _, path, doc = saved
    out = tmp_path / "o.json"
    assert main(["export", str(path), "--path", str(out), "--frame-id", "yard", "--stamp", "1700000000.25"]) == 0
    p = json.loads(out.read_text())
    tr = doc["trajectory"]
    assert p["header"] == {"stamp": {"sec": 1700000000, "nanosec": 250000000}, "frame_id": "yard"}
    assert len(p["poses"]) == len(tr["t"])
    for k, pose in enumerate(p["poses"]):
        st = pose["header"]["stamp"]
        assert pose["header"]["frame_id"] == "yard" and 0 <= st["nanosec"] < 10**9
        assert abs((st["sec"] - 1700000000) + st["nanosec"] * 1e-9 - 0.25 - tr["t"][k]) <= 1e-9
        pos, q = pose["pose"]["position"], pose["pose"]["orientation"]
        assert (pos["x"], pos["y"], pos["z"]) == (tr["x"][k], tr["y"][k], 0.0)
        assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0, abs_tol=1e-12)
        yaw = math.atan2(2 * (q["w"] * q["z"] + q["x"] * q["y"]), 1 - 2 * (q["y"] ** 2 + q["z"] ** 2))
        assert abs(math.remainder(yaw - tr["heading"][k], 2 * math.pi)) < 1e-12


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d.pop("trajectory"), "trajectory: missing (a plan with status 'ok' has no trajectory to use)"),
    (lambda d: d["trajectory"]["x"].pop(), "trajectory.x: has"),
    (lambda d: d.update(schema="other"), "schema: must be 'rtplan.plan/1', got 'other'"),
    (lambda d: d["trajectory"]["articulation"].clear(),
     "trajectory.articulation: has 0 series but the scenario's vehicle has 1 trailer(s)"),
])
def test_bad_plan_files_are_one_line_errors(saved, tmp_path, capsys, mutate, needle):
    _, _, doc = saved
    d = json.loads(json.dumps(doc))
    mutate(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    assert main(["animate", str(TINY), str(p), "-o", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"rtplan: error: {p}: ") and needle in err and "\n" not in err


def test_bad_output_choices_are_one_line_errors(saved, tmp_path, capsys):
    _, path, _ = saved
    assert main(["animate", str(TINY), str(path), "-o", str(tmp_path / "x.avi")]) == 2
    assert main(["animate", str(TINY), str(path), "-o", str(tmp_path / "x.gif"), "--fps", "0"]) == 2
    assert main(["export", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["rtplan: error: -o: must end in .gif, .mp4 (needs ffmpeg) or .png (one frame), got x.avi",
                   "rtplan: error: --fps: must be positive, got 0.0",
                   "rtplan: error: export: name at least one output: --csv FILE and/or --path FILE"]
