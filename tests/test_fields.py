"""Checked config fields (tgo.core.checked_fields): one check per field, shared by PlannerConfig and the Hydra schemas."""

from __future__ import annotations

import dataclasses

import pytest

import tgo
from tgo.core.checked_fields import check_fields, count, field_type, flag, number


@dataclasses.dataclass(frozen=True)
class Search:
    iterations: int = count(200)
    budget: int | None = count(None, low=1, optional=True)
    step: float = number(1.0, gt=0)
    shrink: float = number(0.5, gt=0, lt=1)
    verbose: bool = flag(False)

    def __post_init__(self):
        check_fields(self, "search")


@pytest.mark.parametrize("kw,message", [
    ({"iterations": 2.5}, "search: expected iterations to be an integer >= 0, got 2.5"),
    ({"iterations": True}, "search: expected iterations to be an integer >= 0, got True"),
    ({"iterations": float("nan")}, "search: expected iterations to be an integer >= 0, got nan"),
    ({"budget": 0}, "search: expected budget to be an integer >= 1, got 0"),
    ({"step": 0.0}, "search: expected step > 0, got 0.0"),
    ({"step": "1"}, "search: expected step > 0 (a finite number), got '1'"),
    ({"step": float("inf")}, "search: expected step > 0 (a finite number), got inf"),
    ({"shrink": 1.0}, "search: expected 0 < shrink < 1, got 1.0"),
    ({"verbose": 1}, "search: expected verbose to be true or false, got 1"),
])
def test_a_bad_value_names_the_field_and_what_was_expected(kw, message):
    with pytest.raises(ValueError) as info:
        Search(**kw)
    assert str(info.value) == message


def test_integral_floats_become_ints_and_none_stays_where_optional():
    s = Search(iterations=20.0)
    assert s.iterations == 20 and type(s.iterations) is int and s.budget is None
    assert [field_type(f) for f in dataclasses.fields(Search)] == [int, int, float, float, bool]


def test_the_hydra_schemas_carry_the_planner_configs_defaults_and_checks():
    from tgo.experiments.config import OptimizerConfig, TgoParams, planner_config, PlanarConfig

    cfg = tgo.PlannerConfig()
    for schema in (OptimizerConfig(), TgoParams()):
        for f in dataclasses.fields(schema):
            value = getattr(schema, f.name)
            assert getattr(value, "value", value) == getattr(getattr(cfg, f.name), "value", getattr(cfg, f.name)), f.name
    with pytest.raises(ValueError, match="expected step_size > 0, got -1.0"):
        OptimizerConfig(step_size=-1.0)
    with pytest.raises(ValueError, match="planner config: expected step_size > 0, got -1.0"):
        tgo.PlannerConfig(step_size=-1.0)
    assert planner_config(PlanarConfig(), "chomp") == tgo.PlannerConfig(method="chomp")


def test_from_mapping_refuses_an_unknown_setting_and_bad_weights():
    with pytest.raises(ValueError, match="unknown setting 'learning_rate'"):
        tgo.PlannerConfig.from_mapping({"iterations": 5, "learning_rate": 0.1})
    with pytest.raises(ValueError, match=r"weights: unknown term\(s\) \['foo'\]"):
        tgo.PlannerConfig(weights={"foo": 1.0})
    with pytest.raises(ValueError, match="expected weights as Weights, 4 numbers"):
        tgo.PlannerConfig(weights=[1.0, 2.0, "a", 3.0])
    assert tgo.PlannerConfig.from_mapping({"weights": {"obs": 100.0}}).weights == tgo.Weights(obs=100.0)


@pytest.mark.parametrize("kw,message", [
    ({"step": "lm", "gradient": "functional"},
     r"planner config: step 'lm' with gradient 'functional'.*the paper's functional gradient belongs to the covariant step"),
    ({"damping": 1e11}, r"planner config: expected min_damping <= damping <= max_damping, got 1e-06, 1e\+11, 1e\+10"),
    ({"max_damping": 0.5}, r"expected min_damping <= damping <= max_damping, got 1e-06, 1, 0.5"),
    ({"min_damping": 2.0}, r"expected min_damping <= damping <= max_damping, got 2, 1, 1e\+10"),
    ({"step_size": 2.0}, r"planner config: expected step_size <= max_step_size, got 2 > 1"),
])
def test_settings_that_contradict_each_other_are_refused_where_the_config_is_built(kw, message):
    with pytest.raises(ValueError, match=message):
        tgo.PlannerConfig(**kw)


def test_the_hydra_optimizer_schema_refuses_the_same_combinations():
    from tgo.experiments.config import OptimizerConfig, PlanarConfig, planner_config

    with pytest.raises(ValueError, match=r"OptimizerConfig: step 'lm' with gradient 'functional'"):
        OptimizerConfig(step="lm", gradient="functional")
    with pytest.raises(ValueError, match=r"OptimizerConfig: expected min_damping <= damping <= max_damping"):
        OptimizerConfig(damping=1e11)
    cfg = PlanarConfig()
    cfg.optimizer.gradient = "functional"  # a Hydra override changes a field after the schema was built
    with pytest.raises(ValueError, match=r"planner config: step 'lm' with gradient 'functional'"):
        planner_config(cfg, "tgo")
    cfg.optimizer.step = "covariant"
    assert planner_config(cfg, "tgo").gradient is tgo.GradientSource.FUNCTIONAL


@pytest.mark.parametrize("weights,message", [
    (dict(obs=-5.0), "weights: expected obs >= 0, got -5.0"),
    (dict(demo=float("nan")), r"weights: expected demo >= 0 \(a finite number\), got nan"),
    (dict(smooth=float("inf")), r"weights: expected smooth >= 0 \(a finite number\), got inf"),
])
def test_weights_are_finite_and_non_negative_where_they_are_built(weights, message):
    with pytest.raises(ValueError, match=message):
        tgo.Weights(**weights)
    (name, value), = weights.items()
    values = [value if k == name else v for k, v in dataclasses.asdict(tgo.Weights()).items()]
    with pytest.raises(ValueError, match="planner config: " + message):
        tgo.PlannerConfig(weights=values)
    with pytest.raises(ValueError, match="planner config: " + message):
        tgo.PlannerConfig(weights=weights)
