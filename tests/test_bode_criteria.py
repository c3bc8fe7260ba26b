"""`mcatune bode` judges against the ranges the run or config names in ``[frequency]
criteria``, not the shipped defaults, unless ``--criteria`` names others."""

from __future__ import annotations

from pathlib import Path

from mcatune.cli import main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CRITERIA = ROOT / "mcatune" / "frequency" / "default_criteria.toml"


def _own_criteria(tmp: Path) -> Path:
    text = DEFAULT_CRITERIA.read_text(encoding="utf-8")
    head, sep, rest = text.partition("[criteria]\n")
    rest = rest.replace('name = "mcatune approximate OMCT-style ranges (not the ICAO envelopes)"',
                        'name = "the lab\'s own surge ranges"', 1)
    rest = rest.replace("approximate = true", "approximate = false", 1)
    path = tmp / "lab_criteria.toml"
    path.write_text(head + sep + rest, encoding="utf-8")
    return path


def test_bode_uses_the_configs_criteria_and_criteria_overrides_them(tmp_path, capsys):
    criteria = _own_criteria(tmp_path)
    config = tmp_path / "run.toml"
    config.write_text(f"""
[trace]
path = "{(ROOT / 'traces' / 'lap_gt_car.csv').as_posix()}"
[frequency]
criteria = "{criteria.name}"
""", encoding="utf-8")
    assert main(["bode", "--config", str(config), "--tests", "surge"]) == 0
    out = capsys.readouterr().out
    assert "ranges: the lab's own surge ranges" in out
    assert "APPROXIMATE" not in out
    assert main(["bode", "--config", str(config), "--tests", "surge",
                 "--criteria", str(DEFAULT_CRITERIA)]) == 0
    out = capsys.readouterr().out
    assert "the lab's own" not in out and "APPROXIMATE" in out
