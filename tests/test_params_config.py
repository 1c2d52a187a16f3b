"""Parameter validation and the TOML configuration schema (issue 2, test 7)."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from hqsym.cli import main
from hqsym.config import ConfigError, load_config, parse_config
from hqsym.params import GAIN_NAMES, PARAM_NAMES, Params
from hqsym.position_law import SaturatedPD, check_assumption4
from hqsym.reference import Circle


def test_defaults_are_exactly_the_papers() -> None:
    p = Params()
    assert p.as_dict() == dict(
        m=0.080,
        g=9.81,
        kp=3.0,
        kv=5.0,
        L=1.0,
        kV0=0.01,
        kz=0.3,
        kq=3.0,
        kb1=1.0,
        k=1.0,
        K=1.0,
        delta=0.5,
        z_max=3.0,
        b1_max=10.0,
        b_max=0.5,
    )
    assert list(p.to_vector()) == [p.as_dict()[n] for n in PARAM_NAMES]
    assert Params.from_vector(p.to_vector()) == p
    # Assumption 4 margin with the default law: 9.81 - 2 sqrt(3) = 6.35; with the paper's circle
    assert check_assumption4(p, SaturatedPD()) == pytest.approx(9.81 - 2 * math.sqrt(3))
    assert check_assumption4(p, SaturatedPD(), Circle()) == pytest.approx(
        9.81 - 2 * math.sqrt(3) - math.radians(20) ** 2
    )


@pytest.mark.parametrize("name", GAIN_NAMES)
@pytest.mark.parametrize(
    ("value", "rule"),
    [
        (0.0, "must be > 0"),
        (-1.0, "must be > 0"),
        (math.nan, "must be finite"),
        (math.inf, "must be finite"),
        (True, "must be a real number"),
        ("3", "must be a real number"),
    ],
)
def test_each_invalid_parameter_is_named(name: str, value: object, rule: str) -> None:
    with pytest.raises(ValueError) as exc:
        Params(**{name: value})
    assert f"parameter {name} = {value!r}: {rule}" in str(exc.value)


@pytest.mark.parametrize("name", GAIN_NAMES)
@pytest.mark.parametrize("value", [1e-7, 2e4])
def test_parameters_are_bounded(name: str, value: float) -> None:
    with pytest.raises(
        ValueError, match=rf"parameter {name} = {value!r}: must lie in \[1e-06, 10000\]"
    ):
        Params(**{name: value})


@pytest.mark.parametrize(("name", "hi"), [("z_max", 1e6), ("b1_max", 1e6), ("b_max", 1e4)])
def test_boxes_may_be_zero_and_are_bounded(name: str, hi: float) -> None:
    assert getattr(Params(**{name: 0.0}), name) == 0.0  # 0: box off / no declared disturbance
    for value in (-1.0, 2 * hi, math.nan):
        with pytest.raises(ValueError, match=f"parameter {name} = "):
            Params(**{name: value})


@pytest.mark.parametrize(
    ("values", "rule"),
    [
        ({"b_max": 1.0}, "b_max < K"),
        ({"K": 0.4}, "b_max < K"),
        ({"z_max": 0.5}, "Sat_K(z_max) > b_max"),  # K tanh(0.5) = 0.46 < 0.5
        ({"b1_max": 0.5}, "b1_max > b_max"),
        ({"b1_max": 0.3, "b_max": 0.4}, "b1_max > b_max"),
    ],
)
def test_box_rules_name_the_rule_in_python_and_fail_in_c(values: dict, rule: str) -> None:
    from hqsym.design import default_design
    from hqsym.runtime import CController

    params = Params(**values)  # each value alone is in range
    with pytest.raises(ValueError, match=re.escape(rule)):
        default_design().check_params(params)
    with pytest.raises(ValueError, match="ERR_PARAM"):
        CController(params)
    # and the boxes off are always fine
    off = params.replace(z_max=0.0, b1_max=0.0, b_max=min(params.b_max, 0.5 * params.K))
    default_design().check_params(off)


@pytest.mark.parametrize("delta", [1.0, 1.5])
def test_delta_must_lie_in_open_unit_interval(delta: float) -> None:
    with pytest.raises(ValueError, match=rf"parameter delta = {delta!r}: must lie in \(0, 1\)"):
        Params(delta=delta)


def test_assumption4_reference_free_and_with_reference() -> None:
    with pytest.raises(ValueError, match="Assumption 4 violated: sup|ubar0|"):
        check_assumption4(Params(L=5.0), SaturatedPD())
    fast = Circle(radius=4.0, rate=1.3)  # |ad| = 6.76, 6.76 + 3.46 > 9.81
    check_assumption4(Params(), SaturatedPD())
    with pytest.raises(ValueError, match=r"max\|ad\|"):
        check_assumption4(Params(), SaturatedPD(), fast)


def _cfg(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "hqsym.toml"
    path.write_text(text)
    return path


def test_partial_file_overrides_defaults_and_ints_are_floats(tmp_path: Path) -> None:
    cfg = load_config(
        _cfg(
            tmp_path,
            "kp = 2\nkv = 4.5\nb_max = 0.5\n[reference]\n"
            'kind = "circle"\nradius = 2\nyaw = "phase"\n',
        )
    )
    assert cfg.params == Params(kp=2.0, kv=4.5)
    assert isinstance(cfg.params.kp, float)
    assert cfg.b_max == 0.5
    assert isinstance(cfg.reference, Circle) and cfg.reference.radius == 2.0
    assert load_config(None).params == Params()
    fig = load_config(
        _cfg(tmp_path, '[reference]\nkind = "figure8"\nax = 1\ncenter = [0, 1, -1]\nyaw = 0.5\n')
    ).reference
    assert fig is not None and fig.kind == "figure8" and list(fig.center) == [0, 1, -1]
    hov = load_config(_cfg(tmp_path, '[reference]\nkind = "hover"\nposition = [1, 2, 3]\n'))
    assert hov.reference is not None and hov.reference.kind == "hover"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("kp = true", "config key 'kp': True is a bool, expected a number"),
        ('kp = "3"', "config key 'kp': '3' is a str, expected a number"),
        ("kp = nan", "config key 'kp': nan must be finite"),
        ("kp = -3", "parameter kp = -3.0: must be > 0"),
        ("delta = 1", "parameter delta = 1.0: must lie in (0, 1)"),
        ("Kp = 3", "config key 'Kp': unknown"),
        ("gain = 3", "config key 'gain': unknown"),
        ("L = 5", "Assumption 4 violated"),
        ("b_max = 1.0", "b_max < K (Assumption 3: |b_i| <= b_max < K)' (K = 1.0, b_max = 1.0)"),
        ("b_max = 0.5\nK = 0.4", "(K = 0.4, b_max = 0.5)"),
        ("z_max = 0.5", "rule 'z_max = 0 or (Sat_K(z_max) > b_max and z_max <= 1e+06)'"),
        ("b_max = false", "config key 'b_max': False is a bool"),
        ("kp = [", "malformed TOML"),
        ("kp = 3\nkp = 4", "malformed TOML"),
        ('[reference]\nkind = "spiral"', "config key 'reference.kind': 'spiral' must be one of"),
        ("[reference]\nradius = 1", "config key 'reference.kind': missing"),
        ('[reference]\nkind = "circle"\nwidth = 1', "config key 'reference.width': unknown"),
        ('[reference]\nkind = "circle"\nradius = "big"', "config key 'reference.radius': 'big'"),
        ('[reference]\nkind = "circle"\nradius = -1', "radius = -1.0: must be > 0"),
        ('[reference]\nkind = "circle"\nyaw = "north"', "config key 'reference.yaw': 'north'"),
        ('[reference]\nkind = "hover"\nposition = [1, 2]', "config key 'reference.position'"),
        ('[reference]\nkind = "circle"\nradius = 4\nrate = 1.3', "max|ad|"),
        ("reference = 3", "config key 'reference': must be a table"),
    ],
)
def test_each_config_error(tmp_path: Path, capsys, text: str, message: str) -> None:
    path = _cfg(tmp_path, text)
    with pytest.raises(ConfigError) as exc:
        load_config(path)
    assert message in str(exc.value)
    # the CLI reports it in one line with status 2, no traceback
    inp = tmp_path / "in.csv"
    inp.write_text("x\n")
    assert main(["eval", "--config", str(path), str(inp)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.count("\n") == 1


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="No such file"):
        load_config(tmp_path / "absent.toml")


def test_parse_config_rejects_unknown_parameter_names_via_mapping() -> None:
    with pytest.raises(ValueError, match="unknown parameter 'foo'"):
        Params.from_mapping({"foo": 1.0})
    with pytest.raises(ConfigError):
        parse_config({"m": "heavy"})


def test_runtime_options_in_the_config(tmp_path: Path, capsys) -> None:
    cfg = load_config(_cfg(tmp_path, "z_max = 5\nthrust_max = 1.5\nhold_time = 0.2\n"))
    assert cfg.params.z_max == 5.0 and cfg.options.thrust_max == 1.5
    assert cfg.options.hold_time == 0.2 and cfg.params.b1_max == 10.0
    for text, message in (
        ("hold_time = 11", "runtime option hold_time = 11.0: must lie in [0, 10]"),
        ("fallback_thrust_ratio = -1", "fallback_thrust_ratio = -1.0: must lie in [0, 2]"),
        ("rate_max = true", "config key 'rate_max': True is a bool"),
    ):
        with pytest.raises(ConfigError) as exc:
            load_config(_cfg(tmp_path, text))
        assert message in str(exc.value), str(exc.value)


def test_rate_loop_table_gives_the_rate_gains_per_axis() -> None:
    """``[rate_loop] kw``: one number (every axis) or three, each in (0, 500] 1/s; anything else
    is a one-line error naming the key."""
    from hqsym.config import ConfigError, parse_config

    assert parse_config({}).rate_gain is None
    assert parse_config({"rate_loop": {"kw": 80}}).rate_gain == (80.0, 80.0, 80.0)
    assert parse_config({"rate_loop": {"kw": [84.5, 84.5, 15.0]}}).rate_gain == (84.5, 84.5, 15.0)
    for bad, word in (({"kw": 0}, "(0, 500]"), ({"kw": 501}, "(0, 500]"), ({"kw": [1, 2]}, "three"),
                      ({"kw": "x"}, "expected a number"), ({"gain": 1}, "unknown"), ({}, "missing"),
                      (3, "must be a table")):  # fmt: skip
        with pytest.raises(ConfigError, match=re.escape(word)) as exc:
            parse_config({"rate_loop": bad})
        assert "rate_loop" in str(exc.value) and "\n" not in str(exc.value)


def test_rate_loop_lead_keys() -> None:
    """``[rate_loop] motor_tau`` [0, 0.2] s and ``lead_ratio`` [0.1, 1], together or not at all;
    without them no lead, ``(0, 1)``."""
    from hqsym.config import ConfigError, parse_config

    assert parse_config({}).lead == (0.0, 1.0)
    cfg = parse_config({"rate_loop": {"kw": 100, "motor_tau": 0.035, "lead_ratio": 0.3}})
    assert cfg.lead == (0.035, 0.3) and cfg.rate_gain == (100.0, 100.0, 100.0)
    assert parse_config({"rate_loop": {"motor_tau": 0.02, "lead_ratio": 0.5}}).rate_gain is None
    for bad, word in (({"motor_tau": 0.03}, "go together"),
                      ({"motor_tau": 0.3, "lead_ratio": 0.5}, "[0, 0.2]"),
                      ({"motor_tau": 0.03, "lead_ratio": 0.05}, "[0.1, 1]"),
                      ({"motor_tau": -0.01, "lead_ratio": 0.5}, "[0, 0.2]")):  # fmt: skip
        with pytest.raises(ConfigError, match=re.escape(word)) as exc:
            parse_config({"rate_loop": bad})
        assert "\n" not in str(exc.value)
