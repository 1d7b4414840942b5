"""The reference controller's specimen for any shear tree or matrices: its own C step against the emulator's.

A 5-DOF tree (storeys 1-4, the equipment on storey 2) with modal damping ratios is passed to
the program as its lumped masses and its K and C matrices (``--stiffness-matrix``,
``--damping-matrix``); its exact discretisation in C must give the emulator's response
(:class:`rtdsst.models.es.ESStepper`, scipy) for the same commands, as the chain does.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from rtdsst.link.controller import specimen_arguments

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_link_controller import (  # noqa: E402
    ALL_CHANNELS,
    FIELDS,
    emulator_response,
    errors_against_emulator,
    run,
    sweep,
    udp_config,
)

pytestmark = pytest.mark.realtime  # the reference controller keeps the wall clock

TREE5 = """
[structure]
attached_to = [0, 1, 2, 3, 2]
heights = [0.68, 1.31, 1.94, 2.57, 1.81]
damping_ratios = [0.02, 0.03, 0.03, 0.04, 0.05]
"""


def test_the_default_chain_is_passed_as_its_springs_and_a_tree_as_its_matrices():
    chain = udp_config().structure
    assert specimen_arguments(chain)[2] == "--stiffness"
    tree = udp_config(sensors=TREE5).structure
    args = specimen_arguments(tree)
    assert args[2] == "--stiffness-matrix" and len(args[3].split(",")) == 25 and len(args[5].split(",")) == 25


def test_the_controllers_tree_specimen_agrees_with_the_emulators(binary):
    config = udp_config(1000.0, sensors=ALL_CHANNELS + TREE5)
    n = 2000
    record, summary, _ = run(binary, config, sweep(n, 1e-3), pace=False, timeout=2.0)
    assert record.fault == "" and record.counters["ok"] == n
    want, error = errors_against_emulator(config, record)
    assert np.all(error < 1e-6), dict(zip(FIELDS, error))
    # the tree differs from the chain of the same springs (the test could fail)
    chain = emulator_response(udp_config(1000.0, sensors=ALL_CHANNELS + TREE5.replace(
        "attached_to = [0, 1, 2, 3, 2]", "").replace("1.81]", "3.07]")), record.command)
    assert np.max(np.abs(chain - want)[:, 5]) > 0.05 * np.max(np.abs(want[:, 5]))
