"""Study specs: parsing, the cartesian grid, plant keys, and errors that name the file, table and key."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

from quadopt.errors import QuadoptError, StudyError
from quadopt.studies.spec import load_spec, shipped_specs, spec_from_mapping

BASE = """
[study]
name = "t"
worlds = ["maze1"]
planners = ["astar"]
trajectories = ["bangbang", "minsnap"]
repeats = 2
seed = 3
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def test_a_plugin_sub_table_sets_the_parameters_of_that_plugin_alone(tmp_path: Path) -> None:
    spec = load_spec(write(tmp_path, """
        [study]
        name = "pp"
        worlds = ["maze1"]
        trajectories = ["minsnap"]
        controllers = ["se3", "mpc"]
        [controller_params.se3]
        feedforward = true
        kp_z = 20.0
        [controller_params.mpc]
        horizon_s = 0.5
        """))
    got = {r.params["controller"]: r.config().controller_params for r in spec.runs()}
    assert got["se3"] == {"feedforward": True, "kp_z": 20.0}  # no horizon_s: se3 has none
    assert got["mpc"] == {"horizon_s": 0.5}  # nor feedforward or kp_z: mpc has neither
    # swept in a study of that plugin alone
    one = load_spec(write(tmp_path, BASE + '[sweep]\n"controller_params.se3.kp_z" = [11.0, 20.0]\n', "one.toml"))
    assert sorted({r.config().controller_params["kp_z"] for r in one.runs()}) == [11.0, 20.0]
    # each plugin's own value: two plugins may have one each
    spec = load_spec(write(tmp_path, BASE + """
        controllers = ["se3", "se3-adaptive"]
        [controller_params.se3]
        feedforward = true
        [controller_params.se3-adaptive]
        feedforward = false
        """, "both.toml"))
    assert {r.params["controller"]: r.config().controller_params["feedforward"] for r in spec.runs()} \
        == {"se3": True, "se3-adaptive": False}
    # one parameter, one place: not for every plugin and for one of them too, fixed or swept; and a
    # parameter of one plugin is not swept beside others, whose runs would repeat one flight per value
    two = BASE + 'controllers = ["se3", "se3-adaptive"]\n'
    for text, words in (("[controller_params]\nfeedforward = true\n[controller_params.se3]\nfeedforward = false\n",
                         "feedforward: is also given as se3.feedforward"),
                        ('[controller_params.se3]\nfeedforward = true\n'
                         '[sweep]\n"controller_params.feedforward" = [false, true]\n',
                         "is also set as controller_params.se3.feedforward"),
                        ('[sweep]\n"controller_params.se3.kp_z" = [11.0, 20.0]\n', "the others' runs would repeat"),
                        ('[sweep]\n"controller_params..kp_z" = [11.0, 20.0]\n', "'' is not one of this study's"),
                        ('[controller_params]\n"se3-adaptive.adaptation_gain" = 40.0\n',
                         "in its sub-table, [controller_params.se3-adaptive] adaptation_gain"),
                        ('[controller_params]\n"se3-adaptivee.adaptation_gain" = 40.0\n',
                         "a parameter name has no dot; the parameters of one of this study's controllers "
                         "(se3, se3-adaptive) go in its sub-table"),
                        ('[controller_params.se3]\n"x.kp_z" = 9.0\n', "one level deep"),
                        ('[controller_params.se3.foo]\nbar = 1\n', "[controller_params.se3] foo")):
        with pytest.raises(StudyError, match=re.escape(words)):
            load_spec(write(tmp_path, two + text, "clash.toml"))
    # a sub-table or sweep key naming no plugin of the study, and a reserved key inside one, are refused
    for text, words in (('[controller_params.mcp]\nhorizon_s = 0.5\n', "'mcp' is none of them"),
                        ('[sweep]\n"controller_params.lqr.k" = [1.0, 2.0]\n', "'lqr' is not one of this study's"),
                        ('[trajectory_params.minsnap]\naccel = 2.0\n', "use the accel key")):
        with pytest.raises(StudyError, match=words):
            load_spec(write(tmp_path, BASE + 'controllers = ["se3", "mpc"]\n' + text, "bad.toml"))


def test_a_plant_key_that_replaces_a_named_plants_value_is_warned_about(tmp_path: Path, caplog) -> None:
    from quadopt.studies.hardware import PLANT_PRESETS

    hw = PLANT_PRESETS["hardware-like"]
    assert hw["mocap_latency_s"] != 0.0  # so [plant] mocap_latency_s = 0 replaces it
    spec = load_spec(write(tmp_path, BASE + """
        [sweep]
        plant = ["nominal", "hardware-like"]
        "plant.mass_scale" = [1.0, 1.1]
        [plant]
        mocap_latency_s = 0.0
        """))
    run = next(r for r in spec.runs() if r.params["plant"] == "hardware-like")
    assert run.config().plant["mocap_latency_s"] == 0.0  # the refinement wins, as documented
    text = caplog.text
    assert "[plant] mocap_latency_s = 0.0 replaces hardware-like's mocap_latency_s" in text
    assert any(n.startswith("[plant] mocap_latency_s = 0.0 replaces hardware-like's") for n in spec.notes)
    assert 'the swept "plant.mass_scale" replaces hardware-like\'s mass_scale' in text
    assert "nominal's" not in text  # it sets nothing
    caplog.clear()
    load_spec(write(tmp_path, BASE + f"""
        [sweep]
        plant = ["nominal", "hardware-like"]
        [plant]
        mocap_latency_s = {hw["mocap_latency_s"]!r}
        """, "same.toml"))
    assert "replaces" not in caplog.text  # the same value changes nothing


def test_grid_size_order_and_plant_keys(tmp_path: Path) -> None:
    spec = load_spec(write(tmp_path, BASE + """
        time_limit_s = 0.5
        [sweep]
        margin = [0.15, 0.2, 0.3]
        accel = [0.5, 1.0]
        "plant.mass_scale" = [1.0, 1.1]
        [plant]
        mocap_noise_m = 0.0005
        """))
    assert spec.n_points == 1 * 1 * 2 * 3 * 2 * 2
    assert spec.n_runs == spec.n_points * 2
    runs = spec.runs()
    assert len(runs) == spec.n_runs and len({r.run_id for r in runs}) == spec.n_runs
    p = runs[0].params
    assert p["world"] == "maze1" and p["trajectory"] == "bangbang" and p["margin"] == 0.15
    assert p["plant.mocap_noise_m"] == 0.0005 and p["plant.mass_scale"] == 1.0 and p["time_limit_s"] == 0.5
    cfg = runs[-1].config()
    assert cfg.plant == {"mocap_noise_m": 0.0005, "mass_scale": 1.1}
    assert cfg.margin == 0.3 and cfg.accel == 1.0 and cfg.trajectory == "minsnap" and cfg.time_limit_s == 0.5
    assert spec.swept_keys == ("trajectory", "margin", "accel", "plant.mass_scale")
    # repeats of one point share the parameters and differ in seed and id
    assert runs[0].params == runs[1].params and runs[0].seed != runs[1].seed
    # common random numbers: every point of one repeat has that repeat's seed, so a compared pair
    # (two trajectories, two plants) differs in what is compared, not in sampler seed or noise
    by_repeat: dict[int, set[int]] = {}
    for r in runs:
        by_repeat.setdefault(r.repeat, set()).add(r.seed)
    assert all(len(seeds) == 1 for seeds in by_repeat.values()) and len({*by_repeat[0], *by_repeat[1]}) == 2
    assert spec.runs()[0].config().seed == runs[0].seed


def test_ids_and_seeds_are_stable_and_follow_the_study_seed(tmp_path: Path) -> None:
    a = load_spec(write(tmp_path, BASE + "[sweep]\nmargin = [0.2, 0.3]\n", "a.toml")).runs()
    b = load_spec(write(tmp_path, BASE + "[sweep]\nmargin = [0.2, 0.3]\n", "b.toml")).runs()
    c = load_spec(write(tmp_path, BASE.replace("seed = 3", "seed = 4") + "[sweep]\nmargin = [0.2, 0.3]\n",
                        "c.toml")).runs()
    assert [(r.run_id, r.seed) for r in a] == [(r.run_id, r.seed) for r in b]
    assert not {r.run_id for r in a} & {r.run_id for r in c}
    # an int and a float of the same margin are the same point
    d = load_spec(write(tmp_path, BASE + "[sweep]\nmargin = [0.2, 0.3]\nresolution = [1]\n", "d.toml")).runs()
    e = load_spec(write(tmp_path, BASE + "[sweep]\nmargin = [0.2, 0.3]\nresolution = [1.0]\n", "e.toml")).runs()
    assert [r.run_id for r in d] == [r.run_id for r in e]


def test_plugin_params_sweep_and_fixed(tmp_path: Path) -> None:
    spec = load_spec(write(tmp_path, """
        [study]
        name = "p"
        trajectories = ["minsnap"]
        [sweep]
        "trajectory_params.max_speed" = [2.0, 5.0]
        [planner_params]
        connect_radius = 2
        """))
    cfg = spec.runs()[1].config()
    assert cfg.trajectory_params == {"max_speed": 5.0} and cfg.planner_params == {"connect_radius": 2}


def test_shipped_specs_load_and_are_large_enough() -> None:
    names = shipped_specs()
    assert {"margin_vs_accel", "generator_comparison", "planner_comparison"} <= set(names)
    mva = load_spec("margin_vs_accel")
    assert mva.n_points >= 24 and mva.repeats >= 2
    assert set(mva.trajectories) == {"bangbang", "minsnap"} and len(mva.worlds) == 3
    assert set(load_spec("generator_comparison").trajectories) == {"bangbang", "minsnap", "minjerk", "timeopt"}
    pc = load_spec("planner_comparison.toml", check_problems=False)
    assert "astar" in pc.planners and any(p.startswith("ompl-") for p in pc.planners)


@pytest.mark.parametrize("text, table, key, needle", [
    (BASE + "bogus = 1\n", "study", "bogus", "unknown key"),
    (BASE + "[sweeps]\nmargin = [0.1]\n", "sweeps", None, "unknown table"),
    (BASE + "[sweep]\nmargni = [0.1]\n", "sweep", "margni", "unknown key"),
    (BASE + "[sweep]\nmargin = []\n", "sweep", "margin", "empty list"),
    (BASE + "[sweep]\nmargin = 0.2\n", "sweep", "margin", "must be a list"),
    (BASE + "[sweep]\nmargin = [0.2, -0.1]\n", "sweep", "margin", ">= 0"),
    (BASE + "[sweep]\nmargin = [\"wide\"]\n", "sweep", "margin", "must be a number"),
    (BASE + "[sweep]\naccel = [0.0]\n", "sweep", "accel", "> 0"),
    (BASE + "[sweep]\ntimes = [\"fast\"]\n", "sweep", "times", "heuristic"),
    (BASE + "[sweep]\nresolution = [[0.1, 0.1]]\n", "sweep", "resolution", "three"),
    (BASE + "[sweep]\nworld = [\"maze2\"]\n", "sweep", "world", "[study] worlds"),
    (BASE + "[sweep]\n\"plant.bogus\" = [1.0]\n", "sweep", "plant.bogus", "unknown plant key"),
    (BASE + "[sweep]\n\"plant.mass_scale\" = [0.0]\n", "sweep", "plant.mass_scale", "finite number > 0, got 0.0"),
    (BASE + "[sweep]\n\"plant.mass_scale\" = [-1.0]\n", "sweep", "plant.mass_scale", "finite number > 0, got -1.0"),
    (BASE + "[sweep]\n\"plant.mass_scale\" = [\"a\"]\n", "sweep", "plant.mass_scale", "must be a number, got 'a'"),
    (BASE + "[sweep]\nmargin = [0.2, 0.2]\n", "sweep", "margin", "twice"),
    (BASE + "margin = 0.2\n[sweep]\nmargin = [0.3]\n", "sweep", "margin", "not both"),
    (BASE + "[plant]\nmasss = 1.0\n", "plant", "masss", "unknown plant key"),
    (BASE + "[plant]\nmocap_noise_m = -1.0\n", "plant", "mocap_noise_m", ">= 0"),
    (BASE + "[plant]\nmocap_latency_s = 5.0\n", "plant", "mocap_latency_s", "latency"),
    (BASE + "[plant]\nmass = 0.03\nmass_scale = 1.1\n", "plant", "mass, mass_scale", "exclusive"),
    (BASE + "[planner_params]\nconnect_radius = 99\n", "planner_params", "connect_radius", "connect_radius"),
    (BASE + "[trajectory_params]\nwobble = 1\n", "trajectory_params", "wobble", "unknown parameter"),
    (BASE.replace('["maze1"]', '["maze9"]'), "study", "worlds", "maze9"),
    (BASE.replace('["astar"]', '["dijkstra"]'), "study", "planners", "unknown planner 'dijkstra'"),
    (BASE.replace('"minsnap"]', '"snap"]'), "study", "trajectories", "unknown trajectory generator 'snap'"),
    (BASE.replace('["astar"]', '"astar"').replace('repeats = 2', 'repeats = 0'), "study", "repeats", ">= 1"),
    (BASE.replace('repeats = 2', 'repeats = 1.5'), "study", "repeats", "integer"),
    (BASE.replace('seed = 3', 'seed = "x"'), "study", "seed", "integer"),
    (BASE.replace('name = "t"', 'name = ""'), "study", "name", "non-empty"),
    (BASE.replace('worlds = ["maze1"]', 'worlds = []'), "study", "worlds", "non-empty"),
    (BASE + "plant = 1\n", "study", "plant", "[plant] table"),
    (BASE + "time_limit_s = -1\n", "study", "time_limit_s", "> 0"),
    (BASE + "[controller_params]\nfeedforward = \"yes\"\n", "controller_params", "feedforward", "true or false"),
    (BASE + "[sweep]\n\"controller_params.kp_z\" = [11.0, -1.0]\n", "sweep", "controller_params.kp_z", "must lie in"),
    (BASE + "[controller_params]\nkp_z = -1.0\n", "controller_params", "kp_z", "must lie in"),
    (BASE + "controller = \"se3\"\n", "study", "controller", "[study] controllers"),
    (BASE.replace('trajectories =', 'controllers = ["pid"]\ntrajectories ='), "study", "controllers",
     "unknown controller 'pid'"),
    (BASE + "preroll_s = \"long\"\n", "study", "preroll_s", ">= 0"),
    (BASE.replace('name = "t"', 'name = ".."'), "study", "name", "not . or .."),
    (BASE.replace('name = "t"', 'name = "a\\u0000b"'), "study", "name", "printable"),  # was an internal error
    (BASE.replace('name = "t"', 'name = "a\\u202eb"'), "study", "name", "printable"),
    (BASE + "[trajectory_params]\naccel = 2.0\n", "trajectory_params", "accel", "one place"),
    (BASE + "[sweep]\n\"trajectory_params.times\" = [\"optimised\"]\n", "sweep", "trajectory_params.times",
     "one place"),
    (BASE + "[planner_params]\nseed = 5\n", "planner_params", "seed", "[study] seed"),
    (BASE + "start = [0.5, 0.5]\n", "study", "start", "three numbers"),
    # a start inside an obstacle once inflated: caught before anything runs, naming the point
    (BASE + "start = [1.55, 1.0, 1.0]\n", "study", "start", "inside obstacle"),
    (BASE + "[sweep]\nmargin = [0.05, 0.3]\nstart = [[1.55, 1.0, 1.0]]\n", "sweep", "margin, start", "margin = 0.3"),
    # one grid written two ways is one point: its flights would be compared with themselves
    (BASE + "[sweep]\nresolution = [0.125, [0.125, 0.125, 0.125]]\n", "sweep", "resolution", "lists a value twice"),
    # maze1 starts at (0.6, 0.6, 1.0): nothing to fly, refused before every run errs
    (BASE + "[sweep]\ngoal = [[0.6, 0.6, 1.0]]\n", "sweep", "goal", "start and goal coincide"),
])
def test_errors_name_file_table_and_key(tmp_path: Path, text: str, table: str, key: str | None, needle: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(StudyError) as info:
        load_spec(path)
    msg = str(info.value)
    assert str(path) in msg, msg
    assert f"[{table}]" in msg, msg
    if key is not None:
        assert key in msg, msg
    assert needle in msg, msg


def test_toml_syntax_and_missing_files(tmp_path: Path) -> None:
    with pytest.raises(StudyError, match="not valid TOML"):
        load_spec(write(tmp_path, "[study\nname = 1"))
    with pytest.raises(StudyError, match="shipped"):
        load_spec("no_such_study")
    with pytest.raises(StudyError, match=r"\[study\]: missing"):
        load_spec(write(tmp_path, "[sweep]\nmargin = [0.2]\n"))
    assert issubclass(StudyError, QuadoptError)


def test_relative_world_paths_resolve_against_the_spec(tmp_path: Path) -> None:
    from quadopt.world import load_world

    sub = tmp_path / "specs"
    sub.mkdir()
    load_world("maze1").save(sub / "mine.json")
    spec = load_spec(write(sub, BASE.replace('["maze1"]', '["mine.json"]')))
    assert spec.worlds == ("mine.json",)  # the point names the world as the spec does
    run = spec.runs()[0]
    assert run.params["world"] == "mine.json" and Path(run.world_path) == (sub / "mine.json").resolve()
    assert Path(run.config().world) == (sub / "mine.json").resolve()
    # the same spec and world in another folder: the same runs (a moved study folder resumes)
    moved = tmp_path / "elsewhere" / "specs"
    moved.mkdir(parents=True)
    load_world("maze1").save(moved / "mine.json")
    again = load_spec(write(moved, BASE.replace('["maze1"]', '["mine.json"]'))).runs()
    assert [r.run_id for r in again] == [r.run_id for r in spec.runs()]
    assert again[0].world_path != run.world_path
    # another spelling of the same path is the same world (one name, the same runs); naming it twice is refused
    dotted = load_spec(write(moved, BASE.replace('["maze1"]', '["./mine.json"]'))).runs()
    assert [r.run_id for r in dotted] == [r.run_id for r in again] and dotted[0].params["world"] == "mine.json"
    with pytest.raises(StudyError, match="names one world twice: 'mine.json'"):
        load_spec(write(moved, BASE.replace('["maze1"]', '["mine.json", "./mine.json"]')))
    absolute = str((moved / "mine.json").resolve())
    with pytest.raises(StudyError, match="names one world twice"):  # one file, a relative and an absolute name
        load_spec(write(moved, BASE.replace('["maze1"]', f'["mine.json", "{absolute}"]')))
    # other content under the same name: other runs
    w = load_world("maze2")
    w.save(moved / "mine.json")
    assert not {r.run_id for r in load_spec(write(moved, BASE.replace('["maze1"]', '["mine.json"]'))).runs()} \
        & {r.run_id for r in spec.runs()}


def test_mapping_api_and_label() -> None:
    spec = spec_from_mapping({"study": {"name": "m", "worlds": ["maze2"]}, "sweep": {"margin": [0.2]}},
                             source="<mapping>")
    assert spec.n_runs == 1 and spec.runs()[0].config().world == "maze2"
    with pytest.raises(StudyError, match=r"<mapping>: \[sweep\] margin"):
        spec_from_mapping({"study": {"name": "m"}, "sweep": {"margin": [True]}}, source="<mapping>")


def test_a_study_too_large_for_memory_is_refused_before_its_runs_are_built(tmp_path) -> None:
    """Raising --max-runs does not lift the memory guard: 10^8 runs would need ~100 GB to hold."""
    spec = tmp_path / "huge.toml"
    sweep = "\n".join(f"{k} = [{', '.join(str(v + i / 100) for i in range(10))}]"
                      for k, v in (("accel", 1.0), ("margin", 0.1), ("preroll_s", 0.0), ("goal_tolerance_m", 0.1),
                                   ("settle_time_s", 1.0)))
    spec.write_text(f'[study]\nname = "huge"\nrepeats = 1000\n[sweep]\n{sweep}\n')
    with pytest.raises(StudyError, match=r"would need about 100 GB, more than the 2 GB limit"):
        load_spec(spec, max_runs=10**13)


def test_one_value_written_twice_in_a_sweep_is_refused_whatever_its_spelling(tmp_path: Path) -> None:
    for values in ("[2, 2.0]", "[0.5, 0.50]", '["a", "a"]'):
        with pytest.raises(StudyError, match="lists a value twice"):
            load_spec(write(tmp_path, BASE + f'[sweep]\n"trajectory_params.max_speed" = {values}\n'))
    one = BASE.replace('"bangbang", ', "")  # minsnap alone takes max_speed
    spec = load_spec(write(tmp_path, one + '[sweep]\n"trajectory_params.max_speed" = [2, 3.0]\n'))
    assert spec.n_points == 2


def test_a_spec_or_study_file_too_large_for_the_memory_limit_is_not_read(tmp_path: Path, monkeypatch, caplog) -> None:
    """A 2500 MB spec was read whole (5.3 GB of memory) before "not valid TOML": now it is refused
    from its size, as world files are; a study.json like it is ignored with a warning."""
    from quadopt.errors import ResourceLimitError
    from quadopt.resources import MEMORY_LIMIT_ENV
    from quadopt.studies.records import read_study_file

    monkeypatch.setenv(MEMORY_LIMIT_ENV, "0.01")  # 10 MB
    big = tmp_path / "big.toml"
    with big.open("wb") as f:
        f.truncate(50_000_000)  # sparse: nothing is written
    with pytest.raises(ResourceLimitError, match="big.toml"):
        load_spec(big)
    (tmp_path / "study.json").write_bytes(b"")
    with (tmp_path / "study.json").open("wb") as f:
        f.truncate(50_000_000)
    assert read_study_file(tmp_path) is None and "study.json is unreadable" in caplog.text


def test_a_spec_with_a_byte_order_mark_reads_and_a_fifo_world_is_refused(tmp_path) -> None:
    """Some editors start a UTF-8 file with a byte-order mark: the spec reads as without it. A world
    that is a FIFO would block a study (it reads each world more than once): refused, naming it."""
    import os

    body = '[study]\nname = "bom"\nworlds = ["maze1"]\n[sweep]\naccel = [1.0, 2.0]\n'
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbf" + body.encode())
    (tmp_path / "plain.toml").write_text(body)
    a, b = load_spec(str(tmp_path / "bom.toml")), load_spec(str(tmp_path / "plain.toml"))
    assert a.n_runs == b.n_runs == 2 and [r.run_id for r in a.runs()] == [r.run_id for r in b.runs()]
    os.mkfifo(tmp_path / "w.json")
    (tmp_path / "fifo.toml").write_text('[study]\nname = "f"\nworlds = ["w.json"]\n')
    with pytest.raises(StudyError, match=r"worlds: w.json: not a regular file \(a FIFO"):
        load_spec(str(tmp_path / "fifo.toml"))
