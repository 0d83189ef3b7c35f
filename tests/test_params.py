"""Parameter files: every value validated, errors name the file and key, nothing half-loaded."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from sitl.control.gains import load_controllers
from sitl.paramfile import PARAMS_DIR, ParamError
from sitl.vehicle import load_vehicle

NAVI = (PARAMS_DIR / "vehicles" / "navi.toml").read_text()


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    assert old in NAVI, old
    p = tmp_path / "bad.toml"
    p.write_text(NAVI.replace(old, new, 1))
    return p


def test_presets_load_with_thesis_values():
    navi, spiri = load_vehicle("navi"), load_vehicle("spiri")
    assert navi.mass == 1.10 and spiri.mass == 0.93
    # Spiri's k is a reading: Table 3-2 prints 40.0, read as 140 (params/vehicles/spiri.toml)
    assert navi.k_contact == 372.0 and spiri.k_contact == 140.0
    assert spiri.inertia[0, 0] == pytest.approx(8.737e-3)
    # k_t read per RPM²: hover at ~5,570 RPM
    assert navi.hover_speed * 60 / (2 * np.pi) == pytest.approx(5568, rel=1e-3)
    np.testing.assert_array_equal(spiri.bumper_centre, spiri.rotor_pos)


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ("mass = 1.10", "mass = -1.10", r"'inertia\.mass' got -1\.1, expected a number in \(0"),
        ("mass = 1.10", 'mass = "heavy"', r"'inertia\.mass' got 'heavy' \(str\)"),
        ("mass = 1.10  # kg\n", "", r"missing key 'inertia\.mass'"),
        ("exponent = 0.66", "exponent = 0.66\nexponnent = 1", r"unknown key 'contact\.exponnent'"),
        (
            "[1.122e-2, -5.62e-5, -1.42e-8]",
            "[-1.122e-2, -5.62e-5, -1.42e-8]",
            r"not positive definite",
        ),
        ("[1.122e-2, -5.62e-5, -1.42e-8]", "[1.122e-2, 5.62e-5, -1.42e-8]", r"not symmetric"),
        (
            'tilt_axis = "longitudinal"',
            'tilt_axis = "sideways"',
            r"one of 'longitudinal', 'radial'",
        ),
        ("radius = 0.125", "radius = [0.125]", r"'bumpers\.radius' got \[0\.125\]"),
        ("spin = [-1.0, 1.0, -1.0, 1.0]", "spin = [-1.0, 0.5, -1.0, 1.0]", r"only \+1 or -1"),
        ("position = [0.019, 0.0081, -0.048]", "position = [0.019, 0.0081]", r"shape \(2,\)"),
    ],
)
def test_bad_vehicle_files_are_rejected_with_file_and_key(tmp_path, old, new, pattern):
    path = _variant(tmp_path, old, new)
    with pytest.raises(ParamError) as err:
        load_vehicle(path)
    assert str(path) in str(err.value)
    assert re.search(pattern, str(err.value)), str(err.value)


def test_every_problem_is_reported_at_once(tmp_path):
    text = NAVI.replace("mass = 1.10", "mass = 0").replace("restitution = 0.90", "restitution = 2")
    p = tmp_path / "two.toml"
    p.write_text(text)
    with pytest.raises(ParamError) as err:
        load_vehicle(p)
    assert "inertia.mass" in str(err.value) and "contact.restitution" in str(err.value)


def test_unknown_preset_and_bad_toml(tmp_path):
    with pytest.raises(ParamError, match=r"unknown vehicle 'navy' .*known: navi, spiri"):
        load_vehicle("navy")
    p = tmp_path / "broken.toml"
    p.write_text("mass = = 1")
    with pytest.raises(ParamError, match="not valid TOML"):
        load_vehicle(p)


def test_controller_gains_validate(tmp_path):
    text = (PARAMS_DIR / "controllers.toml").read_text().replace("rate = 200.0", "rate = -5")
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ParamError, match=r"'rate' got -5"):
        load_controllers(p)
    assert load_controllers().rate == 200.0


# ----- the pipeline's parameters: declared once (crp_onboard.params) -------------------------


def test_pipeline_defaults_are_the_shipped_file():
    """The dataclasses' defaults, the validator and params/pipeline.toml cannot disagree: the
    file is written from the declarations, and loading it gives the defaults."""
    from crp_onboard import paramdoc
    from crp_onboard.params import SECTIONS, PipelineParams, load_params

    assert paramdoc.main(["--check"]) == 0, "run python -m crp_onboard.paramdoc"
    shipped, default = load_params(), PipelineParams()
    for section in SECTIONS:
        a, b = getattr(shipped, section), getattr(default, section)
        for name in vars(b):
            assert np.array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name))), (
                f"[{section}].{name}"
            )


def test_every_pipeline_parameter_is_declared_with_range_unit_and_description():
    from crp_onboard.params import SECTIONS, declarations

    for section, cls in SECTIONS.items():
        for name, spec in declarations(cls).items():
            assert len(spec.description) > 15, f"[{section}].{name}: no description"
            if spec.kind in ("float", "int", "array"):
                assert spec.low is not None and spec.high is not None, f"[{section}].{name}"
                assert spec.low <= np.min(spec.default) and np.max(spec.default) <= spec.high
            if spec.kind == "str" and spec.choices is not None:
                assert spec.default in spec.choices, f"[{section}].{name}"
            elif spec.kind == "str":  # free text (mode lists): its form is checked at load
                assert name.endswith("_modes"), f"[{section}].{name}: text without a check"


def test_a_partial_pipeline_file_takes_the_shipped_defaults(tmp_path):
    """A file with one key changed runs the shipped pipeline otherwise (the robust detector,
    not the thesis's: a partial file once silently switched detectors)."""
    from crp_onboard.params import DEFAULT_FILE, load_params

    text = DEFAULT_FILE.read_text(encoding="utf-8")
    fuzzy = text[text.index("[fuzzy.output]") :]
    partial = tmp_path / "partial.toml"
    partial.write_text("[reorientation]\ntimeout = 2.0\n\n" + fuzzy, encoding="utf-8")
    p = load_params(partial)
    assert p.reorientation.timeout == 2.0
    assert p.identification.detector == "robust"
    assert p.reorientation.vertical_damping == load_params().reorientation.vertical_damping


def test_a_changed_declaration_is_caught_until_the_file_is_rewritten(monkeypatch, tmp_path):
    from crp_onboard import paramdoc

    toml = tmp_path / "pipeline.toml"
    toml.write_text(paramdoc.TOML_FILE.read_text(encoding="utf-8").replace(
        "timeout = 3.0", "timeout = 4.0"), encoding="utf-8")  # fmt: skip
    monkeypatch.setattr(paramdoc, "TOML_FILE", toml)
    assert paramdoc.main(["--check"]) == 1
    assert paramdoc.main([]) == 0 and paramdoc.main(["--check"]) == 0
    assert "\ntimeout = 3.0\n" in toml.read_text(encoding="utf-8")
