import pytest

from footfe.config import ConfigError, default_config_yaml, load_config, load_config_text


def test_default_yaml_round_trips_to_the_thesis_defaults():
    cfg = load_config_text(default_config_yaml())
    assert cfg.loading.target_grf == 623.1 and cfg.pad.thickness == 6.8 and cfg.materials.soft_tissue["alpha"] == [5.5]
    assert [c.name for c in cfg.loading.cases] == ["baseline"]  # what `footfe run` with no arguments solves


def test_the_thesis_cases_example_defines_both_cases_and_keeps_every_other_default():
    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[1] / "examples" / "thesis_cases.yaml")
    assert [c.name for c in cfg.loading.cases] == ["baseline", "toe_flexors_off"]
    assert cfg.loading.cases[1].muscle_scale == {"flexor hallucis longus": 0.0, "flexor digitorum longus": 0.0}
    base = load_config_text("")
    assert cfg.model_dump(exclude={"loading": {"cases"}}) == base.model_dump(exclude={"loading": {"cases"}})


@pytest.mark.parametrize(
    "text,match",
    [
        ("frictoin: {mu: 0.5}", r"frictoin: unknown key \(did you mean 'friction'\?\); allowed: .*friction"),
        ("loading: {target_gfr: 600}", r"loading.target_gfr: unknown key \(did you mean 'target_grf'\?\)"),
        ("resolution: fine", r"resolution: Input should be 'coarse' or 'standard'"),
        ("friction: {mu: -1}", r"friction.mu: Input should be greater than or equal to 0"),
        ("scan: /no/such/scan.nii", "does not exist"),
        ("[1, 2]", "must be a mapping"),
        ("a: [", "not valid YAML"),
        ("loading: {cases: [{name: a}, {name: a}]}", r"loading.cases: .*case names must be unique .*repeated: a"),
        ("loading: {cases: []}", r"loading.cases: List should have at least 1 item"),
        ("materials: {bone_contact_stiffness: null, bone_penetration_tol: 0.1}", r"materials: .*give bone_contact_stiffness"),
        ("materials: {bone_penetration_tol: 0}", r"materials.bone_penetration_tol: Input should be greater than 0"),
    ],
)
def test_bad_config_names_key_and_allowed_values(text, match):
    with pytest.raises(ConfigError, match=match):
        load_config_text(text)


def test_missing_case_file():
    with pytest.raises(ConfigError, match="does not exist"):
        load_config("/no/such/case.yaml")


def test_results_section_defaults_and_measured_pressure(tmp_path):
    text = default_config_yaml()
    assert "results:\n" in text and "measured_pressure: null" in text and "history_vtu: point" in text
    cfg = load_config_text(text)
    assert cfg.results.measured_pressure is None and cfg.results.history_vtu == "point"
    f = tmp_path / "walk.csv"
    f.write_text("0 1\n2 3\n")
    cfg = load_config_text(f"results: {{measured_pressure: {{path: {f}, pitch: [5.08, 7.62], units: N/cm2, mirror: false}}}}")
    mp = cfg.results.measured_pressure
    assert mp.path == f.resolve() and mp.pitch == [5.08, 7.62] and mp.mirror is False and mp.format == "matrix"
    assert load_config_text(f"results: {{measured_pressure: {{path: {f}, format: tekscan, frame: 12}}}}").results.measured_pressure.frame == 12


@pytest.mark.parametrize("body,match", [
    ("{{path: {f}, pitch: 5, mirorr: true}}", r"results.measured_pressure.mirorr: unknown key \(did you mean 'mirror'\?\); allowed: path, format, pitch"),
    ("{{path: {f}}}", r"results.measured_pressure: .*a plain matrix holds no sensor pitch"),
    ("{{path: /no/such/walk.csv, pitch: 5}}", r"results.measured_pressure.path: .*does not exist"),
    ("{{path: {f}, pitch: 5, units: furlong}}", r"results.measured_pressure.units: .*unknown pressure unit 'furlong'"),
    ("{{path: {f}, pitch: [5, 0]}}", r"results.measured_pressure.pitch: .*one or two positive numbers"),
    ("{{path: {f}, format: emed}}", r"results.measured_pressure.format: Input should be 'matrix' or 'tekscan'"),
])
def test_bad_measured_pressure_config(tmp_path, body, match):
    f = tmp_path / "walk.csv"
    f.write_text("0 1\n")
    with pytest.raises(ConfigError, match=match):
        load_config_text("results: {measured_pressure: " + body.format(f=f) + "}")


def test_initial_increment_defaults_per_resolution():
    """Left null, the first TMF increment comes per resolution (footfe.run.INITIAL_INCREMENT): one
    for every resolution the config accepts; a number in the config wins."""
    import typing

    from footfe.config import Config, load_config_text
    from footfe.run import INITIAL_INCREMENT

    assert Config().solver.initial_increment is None
    resolutions = typing.get_args(Config.model_fields["resolution"].annotation)
    assert set(INITIAL_INCREMENT) == set(resolutions) and INITIAL_INCREMENT["coarse"] == 0.2
    assert load_config_text("solver: {initial_increment: 0.1}").solver.initial_increment == 0.1


def test_max_increment_defaults_per_resolution():
    """Left null, the largest TMF increment comes per resolution (footfe.run.MAX_INCREMENT, N)."""
    import typing

    from footfe.config import Config, load_config_text
    from footfe.run import MAX_INCREMENT

    assert Config().solver.max_increment is None
    assert set(MAX_INCREMENT) == set(typing.get_args(Config.model_fields["resolution"].annotation))
    assert MAX_INCREMENT["coarse"] == 550.0
    assert load_config_text("solver: {max_increment: 300}").solver.max_increment == 300
    with pytest.raises(ConfigError, match="max_increment"):
        load_config_text("solver: {max_increment: -1}")
