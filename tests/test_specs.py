"""Spec loading and validation: every error names file, line and field."""

import pytest

from wncs_design.errors import SpecError
from wncs_design.spec.loader import default_spec_path, load_spec

GOOD = """\
plant:
  type: pendulum_manipulator
  h: 0.005
  L: 5
  params: {m1: 0.224, l1: 0.297, J1: 6.6e-3, L0: 0.85, a1: 35.18, a2: 361.7, b1: 361.7}
design:
  d_m: 5
  lqr:
    Q: [10, 1, 10, 1]
    R: 1000
"""


def _write(tmp_path, text, name="s.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _err(tmp_path, text) -> SpecError:
    with pytest.raises(SpecError) as e:
        load_spec(_write(tmp_path, text))
    return e.value


def test_default_spec_is_packaged_and_identical_to_specs_folder(default_spec_file):
    assert default_spec_path().read_bytes() == default_spec_file.read_bytes()
    s = load_spec(default_spec_path())
    assert s.network is not None and [n["name"] for n in s.network.nodes] == ["sensor1", "sensor2"]
    assert s.requirements["min_d_M"] == 17


def test_good_spec_and_defaults(tmp_path):
    s = load_spec(_write(tmp_path, GOOD))
    assert s.design.Q.shape == (4, 4) and s.design.R.shape == (1, 1)
    assert s.plant.params["g"] == 9.81  # default gravity when silent
    assert len(s.sha256) == 64


def test_malformed_yaml_names_line(tmp_path):
    e = _err(tmp_path, "plant:\n  type: [unclosed\n  h: 1\n")
    assert "malformed YAML" in str(e) and e.line is not None and str(e).startswith(str(tmp_path))


def test_a_key_yaml_cannot_construct_is_a_located_error(tmp_path):
    """A tagged key whose value YAML cannot build (found by the spec loader's fuzzing: a
    ``!!binary`` key with bad base64 escaped as a yaml ConstructorError) names its line."""
    e = _err(tmp_path, GOOD.replace("design:", "!!binary desig:"))
    assert "bad key" in str(e) and e.line == 6
    e = _err(tmp_path, "!!binary plant:\n  type: pendulum_manipulator\n")
    assert "bad key" in str(e) and e.line == 1 and "\n" not in str(e)      # one line
    e = _err(tmp_path, GOOD.replace("R: 1000", "R: !!binary x"))
    assert "bad value" in str(e) and e.line == 10 and "\n" not in str(e)


def test_unknown_key_did_you_mean(tmp_path):
    e = _err(tmp_path, GOOD.replace("  d_m: 5", "  d_mm: 5"))
    assert "did you mean 'd_m'" in str(e)
    assert e.line == 7 and e.field == "design.d_mm"


def test_missing_field(tmp_path):
    e = _err(tmp_path, GOOD.replace("  h: 0.005\n", ""))
    assert "missing required field 'h'" in str(e) and e.field == "plant"


def test_wrong_matrix_shape(tmp_path):
    e = _err(tmp_path, GOOD.replace("Q: [10, 1, 10, 1]", "Q: [[1, 0], [0, 1]]"))
    assert "expected a 4 x 4 matrix" in str(e) and e.field == "design.lqr.Q" and e.line == 9


def test_non_finite_number(tmp_path):
    e = _err(tmp_path, GOOD.replace("R: 1000", "R: .nan"))
    assert "finite" in str(e) and e.field == "design.lqr.R"


def test_not_positive_definite(tmp_path):
    e = _err(tmp_path, GOOD.replace("R: 1000", "R: -1"))
    assert "positive definite" in str(e)


def test_missing_file(tmp_path):
    with pytest.raises(SpecError, match="no such file"):
        load_spec(tmp_path / "absent.yaml")


def test_yaml12_exponent_without_dot(tmp_path):
    s = load_spec(_write(tmp_path, GOOD.replace("R: 1000", "R: 1e3")))
    assert s.design.R[0, 0] == 1000.0


def test_generic_state_space_errors(tmp_path):
    e = _err(tmp_path, """\
plant:
  type: state_space
  domain: continuous
  h: 0.1
  L: 0
  A: [[0, 1], [2, -1]]
  B: [[0], [1], [2]]
  C: [[1, 0]]
""")
    assert e.field == "plant.B" and e.line == 7


def test_network_section_shape(tmp_path):
    e = _err(tmp_path, GOOD + "network:\n  nodes:\n    - name: s1\n")
    assert "exactly one of 'model' or 'trace'" in str(e) and e.field == "network.nodes[0]"


def test_spec_error_helper_names_line(paper_spec):
    e = paper_spec.error("design.lqr.R", "bad")
    assert e.line == paper_spec.line_of("design.lqr.R") and "design.lqr.R: bad" in str(e)


def test_design_max_time_constant(tmp_path):
    from wncs_design.errors import SpecError
    from wncs_design.spec.loader import default_spec_path, load_spec

    base = open(default_spec_path()).read()
    assert load_spec(default_spec_path()).design.max_time_constant_s is None
    ok = tmp_path / "ok.yaml"
    ok.write_text(base.replace("design:\n", "design:\n  max_time_constant_s: 0.8\n", 1))
    assert load_spec(ok).design.max_time_constant_s == 0.8
    bad = tmp_path / "bad.yaml"
    bad.write_text(base.replace("design:\n", "design:\n  max_time_constant_s: -1\n", 1))
    with pytest.raises(SpecError, match="max_time_constant_s.*seconds > 0"):
        load_spec(bad)


def test_output_bounds_key_validated_with_a_located_error(tmp_path):
    import math

    s = load_spec(_write(tmp_path, GOOD))
    # default derived from the plant: 100 x the 30 deg divergence criterion per angle output
    assert s.plant.output_bounds.tolist() == [100 * math.radians(30)] * 2
    s = load_spec(_write(tmp_path, GOOD.replace("  L: 5\n", "  L: 5\n  output_bounds: [3, 1.5]\n")))
    assert s.plant.output_bounds.tolist() == [3.0, 1.5]
    e = _err(tmp_path, GOOD.replace("  L: 5\n", "  L: 5\n  output_bounds: [3]\n"))
    assert e.line == 5 and "plant.output_bounds" in str(e) and "2 positive" in str(e)
    e = _err(tmp_path, GOOD.replace("  L: 5\n", "  L: 5\n  output_bounds: [3, -1]\n"))
    assert "plant.output_bounds[1]" in str(e) and "positive" in str(e)


def test_network_auth_names_the_key_never_holds_it(tmp_path, monkeypatch):
    """network.auth: exactly one of key_env / key_file, located errors; spec_key reads it."""
    from wncs_design.errors import DataError
    from wncs_design.spec.loader import spec_key

    net = "network:\n  nodes:\n    - name: s1\n      model: {preset: calm}\n  auth:\n"
    e = _err(tmp_path, GOOD + net + "    key: secret-in-the-spec\n")
    assert e.field == "network.auth.key" and e.line is not None
    e = _err(tmp_path, GOOD + net + "    key_env: WNCS_KEY\n    key_file: k\n")
    assert "exactly one" in str(e) and e.field == "network.auth"
    e = _err(tmp_path, GOOD + net + "    key_env: 'not a name!'\n")
    assert e.field == "network.auth.key_env"
    s = load_spec(_write(tmp_path, GOOD + net + "    key_env: WNCS_TEST_SPEC_KEY\n"))
    monkeypatch.setenv("WNCS_TEST_SPEC_KEY", "sixteen bytes or more")
    assert spec_key(s) == b"sixteen bytes or more"
    monkeypatch.delenv("WNCS_TEST_SPEC_KEY")
    with pytest.raises(DataError, match="WNCS_TEST_SPEC_KEY"):
        spec_key(s)
    (tmp_path / "key").write_bytes(b"a key in a file, 16+\n")
    s = load_spec(_write(tmp_path, GOOD + net + "    key_file: key\n"))
    assert spec_key(s) == b"a key in a file, 16+"
    assert spec_key(load_spec(_write(tmp_path, GOOD))) is None
