"""A tree specimen and a specimen from files run through the in-process loop like the paper's chain.

5 DOFs each (the wire layout of today carries 5): a 3-storey frame with one equipment item on
storey 2 and one on the roof, and a 5-DOF files specimen. The loop's equipment-top and
structure-top accelerations (the model's ``top_equipment_dof``, ``top_storey_dof``) must
follow the integrated ESS-eq solution of the same specimen on the same soil, as the
chain's do.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import scipy.io
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _small_case import SMALL_SOIL_TOML  # noqa: E402
from _specimens import spring_matrices  # noqa: E402
from rtdsst.config import parse_config  # noqa: E402

LOOP_TOML = SMALL_SOIL_TOML + """
[motion]
source = "elcentro"
level = "8-frequent"
duration = 2.0
[loop]
mode = "lockstep"
"""

#: storeys 1-3, equipment 4 on storey 2, equipment 5 on the roof (storey 3)
TREE = """
[structure]
labels = ["storey 1", "storey 2", "roof", "pump", "antenna"]
masses = [1700.0, 1700.0, 1540.0, 120.0, 60.0]
stiffnesses = [2.4e6, 3.8e6, 3.8e6, 1.2e5, 6.0e4]
damping_ratios = [0.02]
heights = [0.68, 1.31, 1.94, 1.71, 2.44]
attached_to = [0, 1, 2, 2, 3]
equipment = [4, 5]
"""

#: The paper's chain on this small case: 5.3 % (equipment) and 3.9 % (structure top) NRMS, peaks within
#: 0.04 %: the compensated table and the load's filter, not the specimen
NRMS_LIMIT_PCT = 8.0
PEAK_LIMIT_PCT = 0.5


def _loop(config):
    """The in-process loop of ``config``: its trace and its reduced model."""
    from rtdsst.loop import build
    from rtdsst.loop.blocks import LoopBlocks
    from rtdsst.loop.reference import run_blocks

    model = build.build_reduced_model_cached(config)
    soil = build.build_soil_block(config, state_space=model.state_space)
    blocks = LoopBlocks(soil, build.build_compensator_block(config), build.build_emulator_block(config),
                        build.loop_dt(config))
    return run_blocks(blocks), model


def _against_ess_eq(trace, model, es):
    """Equipment-top and structure-top errors of the loop against the ESS-eq integration of ``es``."""
    from rtdsst.analysis.campaign import _loop_vs
    from rtdsst.sim.integrated import simulate

    ess_eq = simulate("ess-eq", es, trace.column("reference", "ug"), trace.dt, soil=model.soil_block, dt=trace.dt)
    return _loop_vs(trace, {"ess-eq": ess_eq}, es)["ess-eq"]


def _follows(errors) -> bool:
    return all(r["nrms_pct"] < NRMS_LIMIT_PCT and abs(r["peak_error_pct"]) < PEAK_LIMIT_PCT for r in errors.values())


def test_a_tree_and_a_files_specimen_run_in_the_loop_and_follow_the_integration(tmp_path):
    from rtdsst.models.es import ESModel

    trace, model = _loop(parse_config(LOOP_TOML + TREE))
    es = model.es
    assert es.top_equipment_dof == 4 and es.top_storey_dof == 2
    errors = _against_ess_eq(trace, model, es)
    assert _follows(errors), errors
    # against the chain of the same springs (the antenna on the pump), the loop's tree does not follow
    chain = ESModel(es.masses, es.stiffnesses, None, [0.68, 1.31, 1.94, 2.1, 2.44], labels=es.labels,
                    modal_damping=(0.02,), equipment=(4, 5))
    assert not _follows(_against_ess_eq(trace, model, chain))

    M, K, C = spring_matrices([1700.0, 1700.0, 1700.0, 1540.0, 90.0], [2.4e6, 3.8e6, 3.8e6, 3.8e6, 9.3e4],
                              [4463.0, 7061.0, 7061.0, 7061.0, 42.0])
    for name, a in (("M", M), ("K", K), ("C", C)):
        scipy.io.mmwrite(str(tmp_path / f"{name}.mtx"), sp.coo_matrix(a))
    trace, model = _loop(parse_config(LOOP_TOML + """
[structure]
source = "files"
heights = [0.68, 1.31, 1.94, 2.57, 3.07]
labels = []
damping_ratios = []
[structure.files]
mass = "M.mtx"
stiffness = "K.mtx"
damping = "C.mtx"
""", base_dir=tmp_path))
    es = model.es
    assert not es.has_springs and es.top_equipment_dof == 4 and es.top_storey_dof == 3
    np.testing.assert_allclose(es.K, K)
    errors = _against_ess_eq(trace, model, es)
    assert _follows(errors), errors
