"""``inspect --template`` (a mapping skeleton for a vendor FMU) and ``inspect`` of a washout."""

from __future__ import annotations

from pathlib import Path

from test_cli import error_line

from mcatune.builder import ensure_fmu
from mcatune.cli import main
from mcatune.fmu.checks import check_platform_fmu
from mcatune.fmu.mapping import load_mapping
from mcatune.fmu.template import mapping_template, words
from mcatune.tuning.space import search_space_from_fmu

ROOT = Path(__file__).resolve().parents[1]


def test_words_split_names():
    assert words("leg3_len_mm") == ["leg", "len", "mm"]
    assert words("surgeSetpointMM") == ["surge", "setpoint", "mm"]


def test_vendor_skeleton_is_the_hand_written_mapping(tmp_path, capsys):
    """The stand-in vendor FMU's skeleton maps exactly what fmus/vendor_example.toml maps,
    including the heave sign its descriptions give ('positive down')."""
    vendor = ensure_fmu("MCAPlatforms.VendorLikeHexapod")
    out = tmp_path / "vendor.toml"
    assert main(["inspect", str(vendor), "--template", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text()
    assert "CHECK sign: its description says 'down'" in text
    got = load_mapping(out)
    want = load_mapping(ROOT / "fmus" / "vendor_example.toml")
    assert got.inputs == want.inputs
    assert got.outputs == {k: v for k, v in want.outputs.items() if k in got.outputs}
    assert set(want.outputs) - set(got.outputs) <= {"limit_flag"}  # optional, not a pose
    assert got.actuators == want.actuators and got.n_actuators == want.n_actuators == 6
    assert got.dofs == want.dofs
    assert check_platform_fmu(vendor, got) == []
    assert got.fmu.resolve() == vendor.resolve()


def test_contract_names_give_axis_checks_and_a_missing_dof_a_comment():
    """Our 3-DoF rig uses bare x/y/z (the contract's, but a vendor's could be swapped):
    every bare match carries a CHECK axis comment."""
    rig = ensure_fmu("MCAPlatforms.Rig3DOF")
    text = mapping_template(rig)
    line = next(s for s in text.splitlines() if s.startswith("cmd_x ="))
    assert 'name = "cmd_x"' in line or '"cmd_x"' in line
    assert "CHECK axis: matched by a bare 'x'" in line
    assert 'l = { name = "l_{i}"' in text or 'l = "l_{i}"' in text
    assert "actuators = 3" in text


def test_template_refuses_an_existing_file(tmp_path, capsys):
    vendor = ensure_fmu("MCAPlatforms.VendorLikeHexapod")
    out = tmp_path / "m.toml"
    out.write_text("# mine\n")
    assert main(["inspect", str(vendor), "--template", "--out", str(out)]) == 2
    assert "exists" in error_line(capsys)
    assert out.read_text() == "# mine\n"
    assert main(["inspect", str(vendor), "--template", "--out", str(out), "--force"]) == 0
    assert "[inputs]" in out.read_text()
    capsys.readouterr()
    assert main(["inspect", str(vendor), "--out", str(out)]) == 2
    assert "--out needs --template" in error_line(capsys)


def test_inspect_of_a_washout_lists_its_tunable_parameters(capsys):
    washout = ensure_fmu("MCATune.ClassicalWashout")
    assert main(["inspect", str(washout)]) == 0
    out = capsys.readouterr().out
    assert "This is a washout" in out and "does NOT fulfil" not in out
    names = search_space_from_fmu(washout).names
    assert f"tunable parameters ({len(names)})" in out
    listed = [line.split()[0] for line in out.splitlines() if line.startswith("    ")
              and not line.strip().startswith("name")]
    assert listed == list(names)
