"""The perifem command: every subcommand has --help; mesh and shapes report real numbers."""
import json

import pytest

from perifem.cli import build_parser, main


def _subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


@pytest.mark.parametrize("command", _subcommands())
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as stop:
        main([command, "--help"])
    assert stop.value.code == 0
    assert "usage: perifem " + command in capsys.readouterr().out


def test_mesh_reports_area_error(capsys, tmp_path):
    assert main(["mesh", "cross", "--set", "hook=1.0", "--size", "1e-3", "--h", "1e-4",
                 "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    a, w, k = 1e-3, 0.25e-3, 1e-3  # 4 a w - w^2 + 4 k w: two crossing bars and four caps
    assert report["measure_exact"] == pytest.approx(4 * a * w - w * w + 4 * k * w, rel=1e-12)
    assert abs(report["relative_error"]) < 1e-12
    assert (tmp_path / "cross.xdmf").exists()


def test_mesh_curved_error_is_second_order_small(capsys, tmp_path):
    assert main(["mesh", "pacman", "--set", "mouth=60deg", "--h", "0.05", "--out", str(tmp_path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert -2e-3 < report["relative_error"] < 0  # inscribed arcs: slightly too small


def test_bad_parameter_exit_code(capsys, tmp_path):
    assert main(["mesh", "cross", "--set", "hook=2.5", "--out", str(tmp_path)]) == 2
    assert "hook = 2.5 must be < 2*arm = 2" in capsys.readouterr().err


def test_shapes_json_lists_ranges(capsys):
    assert main(["shapes", "--json"]) == 0
    data = {f["family"]: f for f in json.loads(capsys.readouterr().out)}
    assert data["cross"]["params"][0]["name"] == "hook"
    assert data["cshape"]["params"][1]["range"] == "(0, 1)"


@pytest.mark.slow
def test_accessibility_json_keys_and_fft_bracket(capsys):
    assert main(["accessibility", "cross", "--set", "hook=1.0", "--method", "sampled", "--json"]) == 0
    exact = json.loads(capsys.readouterr().out)
    assert set(exact) >= {"accessibility", "inaccessibility", "angular_coverage", "grain_area", "hull_area",
                          "rotations", "arc_segments", "method", "inaccessibility_bracket", "seconds"}
    assert exact["grain_area"] == pytest.approx(1.9375)
    assert main(["accessibility", "cross", "--set", "hook=1.0", "--method", "fft", "--pixel", "0.04", "--json"]) == 0
    fft = json.loads(capsys.readouterr().out)
    lo, hi = fft["inaccessibility_bracket"]
    assert lo <= exact["inaccessibility"] <= hi  # the certified FFT bracket holds the exact value


def test_accessibility_3d_json(capsys):
    assert main(["accessibility", "sphere_pacman", "--set", "mouth=0", "--dim", "3", "--voxel-size", "0.15",
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["voxel_size"] == 0.15 and r["method"] == "fft3d"
    lo, hi = r["inaccessibility_bracket"]
    # a ball is convex: nothing of its hull is out of reach, so both ends of the bracket are 0 (round-off 1e-8)
    assert 0.0 <= lo <= hi <= 1e-6 and r["inaccessibility"] <= 1e-6
