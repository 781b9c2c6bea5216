"""A short run of benchmarks/fuzz_decoders.py: the decoders and the scenario loader raise only
DecodeError / ScenarioError (with one-line messages) on hostile input. The long run (hundreds of
thousands of inputs) is `.venv/bin/python benchmarks/fuzz_decoders.py`, outside `make test`."""

from __future__ import annotations

import time

import pytest

from benchmarks.fuzz_decoders import BYTE_VARIANTS, run
from swarm.messages import MESSAGE_TYPES

EXAMPLES = 60  # hypothesis examples per target: about 9000 inputs in a few seconds


@pytest.mark.timeout(120)
def test_decoders_and_scenario_mappings_reject_hostile_input_cleanly() -> None:
    t0 = time.perf_counter()
    stats = run(EXAMPLES, seed_value=1, only=["decode(", "scenario_from_dict"])
    wall = time.perf_counter() - t0
    assert not stats.failures, "\n".join(stats.failures[:10])
    decoders = {n for n in stats.inputs if n.startswith("decode(")}
    assert decoders == {f"decode({cls.__name__})" for cls in MESSAGE_TYPES}
    assert stats.inputs["decode(FormationMsg)"] == EXAMPLES * (1 + BYTE_VARIANTS)
    assert stats.inputs["scenario_from_dict"] == EXAMPLES
    print(f"fuzz: {stats.total()} inputs in {wall:.1f} s")


@pytest.mark.timeout(120)
def test_yaml_scenario_text_is_rejected_cleanly() -> None:
    stats = run(EXAMPLES, seed_value=1, only=["yaml text", "load_scenario(file)"])
    assert stats.inputs["yaml text"] > EXAMPLES
    assert not stats.failures, "\n".join(stats.failures[:10])
