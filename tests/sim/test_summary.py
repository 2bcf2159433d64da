"""`python -m tools.sim summary`: several reports (benches run side by side) merged into one aggregate."""

from __future__ import annotations

import json

from tools.sim.__main__ import main


def landing(autopilot: str, seed: int, payload: bool, safe: bool, scene: str = "procedural") -> dict:
    return {
        "autopilot": autopilot,
        "seed": seed,
        "payload": payload,
        "scene": f"{scene}:{seed}" if scene == "procedural" else scene,
        "touchdown_safe": safe,
        "clearance_m": 2.0 if safe else 0.0,
        "time_to_land_s": 30.0,
        "target_lost_count": 0,
    }


def test_reports_are_merged_by_scene_autopilot_and_run(tmp_path, capsys):
    a = tmp_path / "a.json"
    b = tmp_path / "b.json"
    a.write_text(json.dumps({"landings": [landing("ardupilot", s, True, s != 2) for s in range(4)]}))
    b.write_text(
        json.dumps(
            {
                "landings": [landing("ardupilot", s, False, s == 0) for s in range(4)]
                + [landing("px4", 0, True, True, scene="ortho:df-blan-pasture")]
            }
        )
    )
    out = tmp_path / "merged.json"
    assert main(["summary", str(a), str(b), "--report", str(out)]) == 0
    agg = json.loads(out.read_text())["aggregate"]
    assert agg["procedural ardupilot/payload"]["touchdown_safe"] == 3
    assert agg["procedural ardupilot/payload"]["safe_rate"] == 0.75
    assert agg["procedural ardupilot/control"]["touchdown_safe"] == 1
    assert agg["ortho:df-blan-pasture px4/payload"]["flown"] == 1
    assert len(json.loads(out.read_text())["landings"]) == 9
    assert json.loads(capsys.readouterr().out) == agg
    assert main(["summary", str(a), "--markdown"]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| scene | autopilot/run | flown |") and table[2].startswith("| procedural |")


def test_a_file_that_is_no_report_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["summary", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.json" in err and "not a tools.sim report" in err


def test_payload_landings_starved_of_cpu_are_counted_apart(tmp_path):
    """A payload whose model takes longer a frame than a target may be old sends nothing: such a
    landing says nothing about payload, so the aggregate counts it and rates the others alone."""
    recs = [landing("ardupilot", s, True, s != 0) for s in range(4)]
    for rec, ms in zip(recs, (900.0, 200.0, 449.0, 450.0), strict=True):
        rec["payload_inference_ms"] = ms
    recs.append(landing("ardupilot", 0, False, False))
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"landings": recs}))
    out = tmp_path / "m.json"
    assert main(["summary", str(a), "--report", str(out)]) == 0
    agg = json.loads(out.read_text())["aggregate"]
    assert agg["procedural ardupilot/payload"]["starved"] == 2  # 900 and 450 ms: not under the 450 ms age
    assert agg["procedural ardupilot/payload"]["safe_rate"] == 0.75
    assert agg["procedural ardupilot/payload"]["safe_rate_fed"] == 1.0
    assert "starved" not in agg["procedural ardupilot/control"]


def test_latest_keeps_the_last_flight_of_a_seed_flown_again(tmp_path):
    first = [landing("ardupilot", s, True, s != 1) for s in range(3)]
    again = [landing("ardupilot", 1, True, True)]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"landings": first}))
    b.write_text(json.dumps({"landings": again}))
    out = tmp_path / "m.json"
    assert main(["summary", str(a), str(b), "--latest", "--report", str(out)]) == 0
    agg = json.loads(out.read_text())["aggregate"]["procedural ardupilot/payload"]
    assert (agg["flown"], agg["touchdown_safe"]) == (3, 3)
    assert main(["summary", str(a), str(b), "--report", str(out)]) == 0  # without it: every flight counts
    agg = json.loads(out.read_text())["aggregate"]["procedural ardupilot/payload"]
    assert (agg["flown"], agg["touchdown_safe"]) == (4, 3)


def test_flights_of_another_mount_or_mission_driver_are_not_pooled(tmp_path):
    recs = [
        landing("ardupilot", 0, True, True),
        {**landing("ardupilot", 0, True, False), "mount": "gimbal"},
        {**landing("ardupilot", 0, True, True), "mount": "gimbal", "mission": "mavsdk"},
    ]
    a, out = tmp_path / "a.json", tmp_path / "m.json"
    a.write_text(json.dumps({"landings": recs}))
    assert main(["summary", str(a), "--report", str(out)]) == 0
    agg = json.loads(out.read_text())["aggregate"]
    assert agg["procedural ardupilot/payload"]["touchdown_safe"] == 1
    assert agg["procedural+gimbal ardupilot/payload"]["touchdown_safe"] == 0
    assert agg["procedural+gimbal+mavsdk ardupilot/payload"]["touchdown_safe"] == 1


def test_picture_names_keep_scenes_apart():
    from tools.sim.commands.common import picture_name

    assert picture_name("procedural:3", "px4", 3, True) == "sim-procedural-px4-3-payload.png"
    real = picture_name("ortho:df-blan-pasture", "ardupilot", 0, False)
    assert real == "sim-ortho_df-blan-pasture-ardupilot-0-control.png"
    assert real != picture_name("procedural:0", "ardupilot", 0, False)
