"""The package declares its inline types (PEP 561) and ships the marker."""

import configparser
from importlib.resources import files
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_py_typed_marker_is_in_the_package_and_in_its_package_data():
    assert files("sb3_rank2reward").joinpath("py.typed").is_file()
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    assert "py.typed" in config["options.package_data"]["sb3_rank2reward"].split()


def test_mypy_checks_the_package_its_scripts_and_runs_in_the_test_command():
    config = configparser.ConfigParser()
    config.read(ROOT / "setup.cfg")
    checked = ["sb3_rank2reward", "benchmarks", "examples", "studies"]
    assert [name.strip() for name in config["mypy"]["files"].split(",")] == checked
    assert "mypy" in config["options.extras_require"]["test"]
    assert f"-m mypy {' '.join(checked)}" in (ROOT / "run").read_text()
