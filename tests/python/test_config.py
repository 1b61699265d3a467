"""One source for every option: the C++ option lists (visit_options) give the bound config
classes, the options table, the Python dataclasses, the YAML file and the CLI flags, and the
defaults agree everywhere; renamed names still work with a warning naming the new one; a bug in
the CLI shows as a bug, a user error as one line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
import warnings

import numpy as np
import pytest

import lidarnn
from conftest import REPO
from lidarnn import _core, cli, config, io, odometry, sequence
from lidarnn.sim import simulate


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    p = tmp_path_factory.mktemp("config") / "drive.pcap"
    simulate(p, frames=3, seed=41, speed_mps=4.0)
    return p


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "lidarnn", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def _parsed(*args):
    return cli.build_parser().parse_args([*map(str, args)])


# ---- the table and the bound classes ----


@pytest.mark.parametrize("which,cls", [("odometry", "OdometryConfig"), ("reader", "ReaderOptions")])
def test_table_rows_are_the_bound_class_properties(which, cls):
    rows = _core.options(which)
    names = [r[0] for r in rows]
    assert len(names) == len(set(names)), "flat names must be unique within a config"
    obj = getattr(_core, cls)()
    for name, kind, default, doc in rows:
        assert kind in ("bool", "int", "float", "str") and doc
        assert getattr(obj, name) == default, name
    assert obj.to_dict() == {r[0]: r[2] for r in rows}


def test_nested_parts_are_the_flat_options():
    c = _core.OdometryConfig(max_bases=3, metric="point_to_point", nnt_m=0.3)
    assert c.cache.max_bases == 3 and c.icp.metric == "point_to_point" and c.nn.nnt_m == 0.3
    c.cache.cache_bytes = 1 << 20
    c.icp.kernel = "huber"
    assert c.cache_bytes == 1 << 20 and c.kernel == "huber"
    r = _core.ReaderOptions(data_port=7000, timeout_s=2)
    assert r.decoder.data_port == 7000 and r.udp.timeout_s == 2.0 and r.decoder.rx_m is None
    r.decoder.rx_m = 0.04
    assert r.rx_m == 0.04
    r.pcap.user_layer_bytes = 4
    assert r.user_layer_bytes == 4


@pytest.mark.parametrize(
    "set_,match",
    [
        (("max_bases", 1.5), "'max_bases' must be an integer"),
        (("cache_bytes", -1), "'cache_bytes' must be a non-negative integer"),
        (("deskew", 1), "'deskew' must be True or False"),
        (("metric", "plane"), "unknown ICP metric 'plane'"),
        (("voxel_m", float("nan")), "'voxel_m' must be a finite number"),
    ],
)
def test_bound_properties_check_as_the_dict_does(set_, match):
    c = _core.OdometryConfig()
    with pytest.raises(lidarnn.Error, match=match):
        setattr(c, *set_)
    with pytest.raises(lidarnn.Error, match=match):
        _core.OdometryConfig(**dict([set_]))
    with pytest.raises(lidarnn.Error, match="unknown option 'max_base'"):
        _core.OdometryConfig(max_base=5)


def test_odometry_keywords_pose_and_enums_still_work(capture):
    frames = list(lidarnn.open(capture))
    T0 = np.eye(4)
    T0[:3, 3] = [1.0, 2.0, 3.0]
    odom = lidarnn.Odometry(max_bases=5, metric="point_to_point", kernel="huber", T_world_first=T0)
    assert np.allclose(odom.register(frames[0]), T0)
    with pytest.raises(TypeError, match="unknown odometry option"):
        lidarnn.Odometry(max_base=5)


# ---- one default everywhere ----


def _flag_defaults(section: str) -> dict:
    args = ["odometry", "in.pcap", "-o", "t.tum"] if section == "odometry" else ["info", "x.pcap"]
    ns = _parsed(*args)
    skip = cli.CONFIG_ONLY.get(section, set())
    return {o.name: getattr(ns, o.name) for o in config.TABLES[section] if o.name not in skip}


def test_defaults_agree_everywhere():
    dumped = config.load_text(config.dump(config.RunConfig()))
    for section, core_cls in (("odometry", "OdometryConfig"), ("reader", "ReaderOptions")):
        struct = getattr(_core, core_cls)().to_dict()  # the C++ struct's member initialisers
        table = {r[0]: r[2] for r in _core.options(section)}
        data = dataclasses.asdict(getattr(config.RunConfig(), section))
        flags = _flag_defaults(section)
        yaml = dataclasses.asdict(getattr(dumped, section))
        for name, value in struct.items():
            assert table[name] == value and data[name] == value and yaml[name] == value, name
            if name in flags:
                assert flags[name] == value, name
        assert set(flags) | cli.CONFIG_ONLY.get(section, set()) >= set(struct)
    assert odometry.DEFAULTS == _core.OdometryConfig().to_dict()
    reader = {r[0] for r in _core.options("reader")}
    assert set(io.OPTIONS) == reader - {"sensor"} | {"msg_dir", "topic"}
    seq = {name: default for name, _, default, _ in sequence.SEQUENCE_OPTIONS}
    assert dataclasses.asdict(config.SequenceConfig()) == seq
    assert _flag_defaults("sequence") == seq


def test_every_option_has_its_flag_and_every_old_flag_an_option():
    p = cli.build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    flags = set(sub.choices["odometry"]._option_string_actions)
    for section, rows in config.TABLES.items():
        for o in rows:
            if o.name not in cli.CONFIG_ONLY.get(section, set()):
                assert cli.flag_of(o.name) in flags, o.name
    names = {o.name for rows in config.TABLES.values() for o in rows}
    for old, new in cli.RENAMED_FLAGS.items():
        assert old in flags and new in names and cli.flag_of(new) in flags


def test_names_carry_units():
    """A float option names its unit (_m, _deg, _s, _rad) or is a fraction; byte counts end in
    _bytes."""
    unitless = {"base_min_inlier_fraction"}
    for rows in config.TABLES.values():
        for o in rows:
            if o.type == "float" and o.name not in unitless:
                assert re.search(r"_(m|deg|s|rad|m2)$", o.name), o.name
            assert not re.search(r"((msop|difop)_port|method|nnt$|max_distance$)", o.name), o.name


# ---- YAML ----


def test_dump_load_round_trip(tmp_path):
    cfg = config.RunConfig()
    cfg = dataclasses.replace(
        cfg,
        reader=config.update(
            cfg.reader, {"rx_m": 0.04, "data_port": 7000, "topic": "/x", "split_deg": -90}, "t"
        ),
        odometry=config.update(
            cfg.odometry,
            {"metric": "point_to_point", "max_range_m": 1e9, "converged_rotation_rad": 3e-7},
            "t",
        ),
        sequence=config.update(cfg.sequence, {"vertical_angles": [-15, 0.5, 15], "rings": 3}, "t"),
    )
    path = tmp_path / "run.yaml"
    path.write_text(config.dump(cfg))
    back = config.load(path)
    assert back == cfg
    assert back.sequence.vertical_angles == [-15.0, 0.5, 15.0]
    assert config.dump(back) == config.dump(cfg)


@pytest.mark.parametrize(
    "text,match",
    [
        (
            "odometry:\n  max_base: 3\n",
            r"unknown odometry option 'max_base'; did you mean 'max_bases'",
        ),
        (
            "reader:\n  max_bases: 3\n",
            r"unknown reader option 'max_bases'; it belongs in section odometry",
        ),
        ("odometry:\n  max_bases: 2.5\n", r"odometry: max_bases must be an integer, got 2.5"),
        ("odometry:\n  deskew: 'yes'\n", r"odometry: deskew must be true or false"),
        ("odometry:\n  voxel_m: abc\n", r"odometry: voxel_m must be a number"),
        ("reader:\n  data_port: null\n", r"reader: data_port must be an integer, got None"),
        ("sequence:\n  vertical_angles: [1, a]\n", "vertical_angles must be a list of numbers"),
        ("mapping:\n  voxel_m: 1\n", r"unknown section 'mapping'"),
        ("- 1\n- 2\n", "a mapping of sections"),
        ("odometry: 3\n", "section odometry: a mapping of options expected"),
        ("odometry: [\n", "not a YAML file"),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(lidarnn.Error, match=match) as e:
        config.load(path)
    assert str(path) in str(e.value)


def test_old_names_in_a_file_warn(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text("reader:\n  msop_port: 7000\n  difop_port: 7001\n")
    with pytest.warns(DeprecationWarning) as seen:
        cfg = config.load(path)
    messages = [str(w.message) for w in seen]
    assert len(messages) == 2 and str(path) in messages[0]
    assert "'msop_port' is deprecated, use 'data_port'" in messages[0]
    assert "'difop_port' is deprecated, use 'info_port'" in messages[1]
    assert (cfg.reader.data_port, cfg.reader.info_port) == (7000, 7001)
    path.write_text("reader:\n  msop_port: 7000\n  data_port: 7000\n")
    with pytest.warns(DeprecationWarning), pytest.raises(lidarnn.Error, match="same option"):
        config.load(path)


# ---- renamed reader options ----


def test_msop_difop_ports_are_deprecated_aliases(capture):
    with pytest.warns(DeprecationWarning) as seen:
        old = list(lidarnn.open(capture, msop_port=6699, difop_port=7788))
    assert [str(w.message) for w in seen] == [
        "lidarnn.open: 'msop_port' is deprecated, use 'data_port' (the old name goes in 0.3)",
        "lidarnn.open: 'difop_port' is deprecated, use 'info_port' (the old name goes in 0.3)",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = list(lidarnn.open(capture, data_port=6699, info_port=7788))
    assert len(old) == len(new) and all(
        np.array_equal(a.xyz, b.xyz, equal_nan=True) for a, b in zip(old, new)
    )
    with pytest.raises(TypeError, match="same option"):
        lidarnn.open(capture, msop_port=6699, data_port=6699)
    with pytest.raises(lidarnn.Error, match="'data_port' must be a UDP port"):
        with pytest.warns(DeprecationWarning):
            lidarnn.open(capture, msop_port=70000)


# ---- the CLI ----


def test_cli_dump_config_loads_back_and_flags_override_the_file(tmp_path, capture):
    r = run_cli(
        "odometry", "--dump-config", "--voxel-m", "0.5", "--no-deskew", "--data-port", "6699"
    )
    assert r.returncode == 0, r.stderr
    path = tmp_path / "run.yaml"
    path.write_text(r.stdout)
    cfg = config.load(path)
    assert cfg.odometry.voxel_m == 0.5 and cfg.odometry.deskew is False
    assert cfg.reader.data_port == 6699
    again = run_cli("odometry", "--config", path, "--dump-config")
    assert again.returncode == 0 and again.stdout == r.stdout
    over = run_cli("odometry", "--config", path, "--voxel-m", "2", "--deskew", "--dump-config")
    cfg2 = config.load_text(over.stdout)
    assert cfg2.odometry.voxel_m == 2.0 and cfg2.odometry.deskew is True
    assert cfg2.reader.data_port == 6699  # from the file
    out = tmp_path / "t.tum"
    run = run_cli("odometry", capture, "-o", out, "--config", path, "--json")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["config"]["voxel_m"] == 0.5 and summary["config"]["deskew"] is False


def test_cli_old_flags_warn_and_still_work():
    r = run_cli(
        "odometry",
        "--dump-config",
        "--voxel",
        "0.5",
        "--msop-port",
        "7000",
        "--max-correspondence",
        "2",
    )
    assert r.returncode == 0, r.stderr
    assert "--voxel is deprecated, use --voxel-m" in r.stderr
    assert "--msop-port is deprecated, use --data-port" in r.stderr
    cfg = config.load_text(r.stdout)
    assert (cfg.odometry.voxel_m, cfg.reader.data_port) == (0.5, 7000)
    assert cfg.odometry.max_correspondence_m == 2.0


def test_cli_bad_config_is_one_line(tmp_path, capture):
    path = tmp_path / "bad.yaml"
    path.write_text("odometry:\n  voxel: 1\n")
    r = run_cli("info", capture, "--config", path)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert str(path) in r.stderr and "'voxel'" in r.stderr and "voxel_m" in r.stderr
    r = run_cli("odometry", capture)
    assert r.returncode == 64 and "-o/--output" in r.stderr  # bad usage


def test_cli_bug_is_a_traceback_and_a_request_to_report(monkeypatch, capsys, capture):
    def broken(a):
        raise TypeError("unsupported operand")

    monkeypatch.setattr(cli.info, "cmd_info", broken)
    assert cli.main(["info", str(capture)]) == cli.EXIT_BUG
    err = capsys.readouterr().err
    assert "Traceback" in err and "TypeError: unsupported operand" in err
    assert "this is a bug in lidarnn" in err and "report it" in err

    def user_error(a):
        raise lidarnn.Error(f"{a.input}: bad")

    monkeypatch.setattr(cli.info, "cmd_info", user_error)
    assert cli.main(["info", str(capture)]) == cli.EXIT_ERROR
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"lidarnn info: error: {capture}: bad"]

    def tool_missing(a):
        from lidarnn.hw import HwError

        raise HwError("verilator not found: install it")

    monkeypatch.setattr(cli.info, "cmd_info", tool_missing)
    assert cli.main(["info", str(capture)]) == cli.EXIT_ERROR
    assert capsys.readouterr().err.strip().splitlines() == [
        "lidarnn info: error: verilator not found: install it"
    ]


# ---- the docs page ----


def test_docs_page_lists_every_option_and_renamed_name():
    page = (REPO / "docs" / "config.md").read_text()
    for section, rows in config.TABLES.items():
        assert f"`{section}:`" in page
        for o in rows:
            assert f"| `{o.name}` |" in page, (section, o.name)
    for old, new in {**io.RENAMED, **cli.RENAMED_FLAGS}.items():
        assert f"`{old}`" in page, old
    assert "docs/gen_config.py" in page
    from importlib.util import module_from_spec, spec_from_file_location

    spec = spec_from_file_location("gen_config", REPO / "docs" / "gen_config.py")
    gen = module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.render(page) == page, "docs/config.md is stale: run python docs/gen_config.py"
