"""The run's settings: how a budget of oracle calls is split by the sampling strategy."""

import pytest

from modeground.config import RunConfig, with_budget
from modeground.errors import InputError


def test_a_uniform_budget_is_one_round_of_that_many_replays():
    config = with_budget(RunConfig(), 1000, "uniform", aimed_share=0.3)
    assert (config.replays.count, config.probes.rounds, config.budget) == (1000, 0, 1000)
    assert config.aimed_limit == 300  # the domain's aimed replays come out of the uniform ones


@pytest.mark.parametrize("sampling, aim", [("active", "uncertainty"), ("boundary", "boundary")])
def test_an_aimed_budget_is_a_uniform_share_then_equal_rounds_that_add_up(sampling, aim):
    config = with_budget(RunConfig(), 1001, sampling, rounds=3, first_share=0.4)
    assert config.probes.aim == aim and config.probes.training == "retrain"
    assert config.probes.budget.count == 200 and config.probes.rounds == 3
    assert config.replays.count == 401  # the remainder stays in the uniform round
    assert with_budget(RunConfig(), 1001, sampling, aimed_share=0.5).aimed_limit == 400  # one uniform is left
    assert config.replays.count + config.probes.rounds * config.probes.budget.count == 1001


def test_a_budget_too_small_for_its_rounds_and_an_unknown_sampling_are_refused():
    with pytest.raises(InputError, match="no replay for each of 3 rounds"):
        with_budget(RunConfig(), 3, "active", rounds=3)
    with pytest.raises(InputError, match="'--sampling' is 'greedy'; expected one of uniform, active, boundary"):
        with_budget(RunConfig(), 100, "greedy")
