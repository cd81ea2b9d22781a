"""The node's settings and command line, without ROS: flags as elsewhere, -h, bad values (issue 8.4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from costmap_learning.adapters.cli import build_parser
from costmap_learning.adapters.cli import main as cli_main
from costmap_learning.adapters.ros.arguments import node_argument_parser, prepare, split_arguments
from costmap_learning.adapters.ros.parameters import (
    PARAMETERS,
    NodeParams,
    check_agreement,
    command_line_params,
    parameters_epilog,
    params_from_mapping,
    unknown_parameters,
)
from costmap_learning.errors import ConfigError

REPO = Path(__file__).resolve().parents[3]


def test_defaults_are_the_documented_ones() -> None:
    params = params_from_mapping({})
    assert params == NodeParams()
    assert (params.lenient_names, params.max_grid_cells, params.max_concurrent_grids) == (False, 1_000_000, 2)
    assert {p.name for p in PARAMETERS} == set(NodeParams.__dataclass_fields__)
    assert all(getattr(params, p.name) == p.default for p in PARAMETERS if p.default is not None)


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"frame_id": ["map"]}, r"~frame_id must be a string, got \['map'\]"),
        ({"lenient_names": "maybe"}, "~lenient_names must be true or false, got 'maybe'"),
        ({"max_grid_cells": 0}, "~max_grid_cells must be a positive whole number, got 0"),
        ({"max_grid_cells": 2.5}, "~max_grid_cells must be a whole number, got 2.5"),
        ({"grid_resolution": float("nan")}, "~grid_resolution must be a positive number, got nan"),
        ({"master_check_period": -1}, r"~master_check_period must be a number >= 0, got -1"),
        ({"columns": {"colour": "c"}}, r"~columns has unknown field\(s\) \['colour'\]"),
    ],
)
def test_bad_values_name_the_parameter(raw: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        params_from_mapping(raw)


def test_echoed_values_are_clipped() -> None:
    with pytest.raises(ConfigError) as raised:
        params_from_mapping({"frame_id": ["x" * 100_000]})
    assert len(str(raised.value)) < 200


def test_command_line_params_read_yaml_like_rospy() -> None:
    found = command_line_params(["_data:=a.csv", "_equal_weights:=true", "__ns:=/robot", "from:=to", "_n:=3"])
    assert found == {"data": "a.csv", "equal_weights": True, "n": 3}
    with pytest.raises(ConfigError, match=r"argument '_frame_id:=\[': the value of ~frame_id is not valid YAML"):
        command_line_params(["_frame_id:=["])


def test_a_flag_and_a_parameter_that_disagree_are_an_error() -> None:
    with pytest.raises(ConfigError, match=r"--data 'a.csv' and the parameter ~data = 'b.csv' .* disagree"):
        check_agreement({"data": "a.csv"}, {"data": "b.csv"}, "on the parameter server")
    # Agreeing (after each is read as its kind), unset and empty parameters are fine.
    check_agreement({"equal_weights": True, "data": "a.csv"}, {"equal_weights": "true", "data": "a.csv"}, "here")
    check_agreement({"data": "a.csv", "frame_id": None}, {"data": "", "frame_id": "odom"}, "here")


def test_unknown_parameters_are_named() -> None:
    assert unknown_parameters({"dat": "x", "data": "y", "lenient": True}) == ["dat", "lenient"]


def test_flags_may_follow_ros_arguments() -> None:
    args = node_argument_parser().parse_args(["_x:=1", "--data", "d.csv", "__ns:=/r", "--lenient-names"])
    flags, ros_args = split_arguments(args)
    assert (flags["data"], flags["lenient_names"], ros_args) == ("d.csv", True, ["_x:=1", "__ns:=/r"])
    assert prepare(flags, ros_args)["data"] == "d.csv"
    flags, _ = split_arguments(node_argument_parser().parse_args(["--data", "d.csv", "--no-publish-grid"]))
    assert (flags["data"], flags["publish_grid"], flags["equal_weights"]) == ("d.csv", False, None)


def test_the_ros_command_takes_the_flags_of_every_other_command() -> None:
    argv = "ros --data d.csv --model m.json --config c.toml --minimum-sample-size 5 --equal-weights _frame_id:=odom"
    args = build_parser().parse_args(argv.split())
    flags, ros_args = split_arguments(args)
    assert (flags["data"], flags["model"], flags["config"]) == ("d.csv", "m.json", "c.toml")
    assert (flags["minimum_sample_size"], flags["equal_weights"], ros_args) == (5, True, ["_frame_id:=odom"])


def test_help_lists_every_private_parameter_with_its_default() -> None:
    text = node_argument_parser().format_help()
    epilog = parameters_epilog()
    assert epilog in text
    for p in PARAMETERS:
        default = "unset" if p.default is None else str(p.default).lower() if isinstance(p.default, bool) else p.default
        assert f"~{p.name} [{default}]" in epilog
    result = subprocess.run(
        [sys.executable, "-m", "costmap_learning.adapters.cli", "ros", "-h"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0
    assert "~lenient_names [false]" in result.stdout and "~max_grid_cells [1000000]" in result.stdout
    assert "--data DATA" in result.stdout


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["_frame_id:=["], "the value of ~frame_id is not valid YAML"),
        (["--data", "a.csv", "_data:=b.csv"], "--data 'a.csv' and the parameter ~data = 'b.csv'"),
        (["_data:=b.csv", "--data", "a.csv"], "--data 'a.csv' and the parameter ~data = 'b.csv'"),
        (["_max_grid_cells:=-3"], "~max_grid_cells must be a positive whole number"),
    ],
)
def test_bad_settings_give_one_fatal_line_and_exit_2(argv: list[str], message: str) -> None:
    # No master is running at this URI: the settings are refused before anything contacts one.
    env = {"ROS_MASTER_URI": "http://127.0.0.1:9", "PATH": "/usr/bin:/bin", "HOME": str(REPO)}
    result = subprocess.run(
        [sys.executable, "-m", "costmap_learning.adapters.cli", "ros", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("[FATAL]") and message in lines[0]
    assert "Traceback" not in result.stderr


def test_cmd_ros_returns_2_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["ros", "_frame_id:=["]) == 2
    err = capsys.readouterr().err
    assert err.startswith("[FATAL]") and err.count("\n") == 1


def test_scheduler_and_table_frame_flags_set_their_parameters() -> None:
    argv = ["ros", "--scheduler", "tcp://10.0.0.5:8786", "_x:=1", "--table-frame", "table_link"]
    flags, ros_args = split_arguments(build_parser().parse_args(argv))
    assert (flags["scheduler"], flags["table_frame"], ros_args) == ("tcp://10.0.0.5:8786", "table_link", ["_x:=1"])
    params = params_from_mapping(prepare(flags, ros_args))
    assert (params.scheduler, params.table_frame) == ("tcp://10.0.0.5:8786", "table_link")
    flags, _ = split_arguments(node_argument_parser().parse_args([]))
    assert (flags["scheduler"], flags["table_frame"]) == (None, None)
    # A flag and the parameter that disagree are refused, naming the flag.
    with pytest.raises(ConfigError, match=r"--table-frame 'a' and the parameter ~table_frame = 'b' .* disagree"):
        prepare({"table_frame": "a"}, ["_table_frame:=b"])
    with pytest.raises(ConfigError, match=r"--scheduler 'tcp://a:1' and the parameter ~scheduler = 'tcp://b:1'"):
        prepare({"scheduler": "tcp://a:1"}, ["_scheduler:=tcp://b:1"])
    epilog = parameters_epilog()
    assert "~scheduler [unset], flag --scheduler:" in epilog and "~table_frame [unset], flag --table-frame:" in epilog
    text = node_argument_parser().format_help()
    assert "--scheduler ADDRESS" in text and "--table-frame FRAME" in text
