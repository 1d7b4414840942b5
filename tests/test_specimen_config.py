"""The specimen's ``[structure]`` keys: trees, equipment, damping ratios, matrix files, and each bad input.

Every bad input is a :class:`~rtdsst.errors.ConfigError` naming the key, the value found and
what was expected; through the command line it is one line on stderr and exit code 2.
"""

from __future__ import annotations

import contextlib
import io
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp

from rtdsst.config.loader import load_config, parse_config
from rtdsst.config.schema import StructureSpec
from rtdsst.errors import ConfigError
from rtdsst.models.es import ESModel

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _specimens import CHAIN3, TREE10, toml_of, write_files_specimen  # noqa: E402


def _structure(spec: dict, source: str = "", base_dir=None):
    return parse_config(toml_of(spec, source), base_dir=base_dir).structure


def _refused(spec: dict, key: str, *found_and_expected: str, source: str = "", base_dir=None) -> str:
    with pytest.raises(ConfigError) as info:
        _structure(spec, source, base_dir)
    message = str(info.value)
    assert f"[structure.{key}]" in message, message
    for words in found_and_expected:
        assert words in message, message
    return message


def test_the_default_is_the_paper_s_chain_with_the_equipment_last():
    es = ESModel.from_spec(StructureSpec())
    assert StructureSpec().source == "shear" and StructureSpec().attached_to == ()
    np.testing.assert_array_equal(es.equipment_dofs, [4])
    np.testing.assert_array_equal(es.storey_dofs, [0, 1, 2, 3])
    assert es.top_storey_dof == 3 and es.has_springs
    np.testing.assert_array_equal(es.parents, [-1, 0, 1, 2, 3])


def test_a_tree_hangs_each_spring_from_its_dof_and_names_its_equipment():
    es = ESModel.from_spec(_structure(TREE10))
    np.testing.assert_array_equal(es.equipment_dofs, [8, 9])
    np.testing.assert_array_equal(es.storey_dofs, np.arange(8))
    assert es.top_storey_dof == 7  # the roof, not equipment 10 above it
    # the drift of equipment 9 is measured from storey 3, of 10 from storey 8
    q = np.arange(10.0) ** 2
    d = es.drifts(q)
    assert d[8] == q[8] - q[2] and d[9] == q[9] - q[7] and d[0] == q[0] and d[4] == q[4] - q[3]
    np.testing.assert_allclose(es.spring_heights, [3.0] * 8 + [9.6 - 9.0, 24.8 - 24.0])
    # a rigid translation strains only the springs on the table
    np.testing.assert_allclose(es.K @ np.ones(10), [TREE10["stiffnesses"][0]] + [0.0] * 9, atol=1e-6)


def test_damping_ratios_give_the_modes_those_ratios_read_from_the_state_space_eigenvalues():
    es = ESModel.from_spec(_structure(CHAIN3))
    assert es.dampings is None
    np.testing.assert_allclose(es.damping_ratios, CHAIN3["damping_ratios"], rtol=1e-10)
    # independent: the eigenvalues of [0 I; -M^-1 K  -M^-1 C] are -zeta w +- i w sqrt(1 - zeta^2)
    n, Minv = 3, np.diag(1.0 / np.array(CHAIN3["masses"]))
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ es.K, -Minv @ es.C]])
    lam = np.linalg.eigvals(A)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]  # by natural frequency |lambda| = omega
    np.testing.assert_allclose(-lam.real / np.abs(lam), CHAIN3["damping_ratios"], rtol=1e-8)
    one = ESModel.from_spec(_structure({**CHAIN3, "damping_ratios": [0.05]}))
    np.testing.assert_allclose(one.damping_ratios, [0.05] * 3, rtol=1e-10)


def test_a_files_specimen_is_its_matrices_with_paths_from_the_toml_s_folder(tmp_path, monkeypatch):
    spec, (M, K, C) = write_files_specimen(tmp_path / "lab")
    (tmp_path / "lab" / "test.toml").write_text(toml_of(spec, "files"))
    monkeypatch.chdir(tmp_path)  # not the TOML's folder
    structure = load_config(tmp_path / "lab" / "test.toml").structure
    assert structure.files.mass == str(tmp_path / "lab" / "spec_M.mtx")
    es = ESModel.from_spec(structure)
    np.testing.assert_allclose(es.M, M)
    np.testing.assert_allclose(es.K, K)
    np.testing.assert_allclose(es.C, C)
    assert not es.has_springs and es.labels[3] == "cabinet" and es.top_storey_dof == 2
    np.testing.assert_array_equal(es.equipment_dofs, [3])
    with_ratios = {**spec, "files": {k: v for k, v in spec["files"].items() if k != "damping"},
                   "damping_ratios": [0.02]}
    es = ESModel.from_spec(_structure(with_ratios, "files", tmp_path / "lab"))
    np.testing.assert_allclose(es.damping_ratios, [0.02] * 4, rtol=1e-10)


# --- bad inputs, one test each ---------------------------------------------------------------------


def test_a_negative_mass_is_refused():
    _refused({**CHAIN3, "masses": [3000.0, -1.0, 2500.0]}, "masses[1]", "-1.0", "> 0")


def test_a_zero_mass_is_refused():
    _refused({**CHAIN3, "masses": [3000.0, 0.0, 2500.0]}, "masses[1]", "0.0", "> 0")


def test_heights_out_of_order_in_a_chain_are_refused():
    _refused({**CHAIN3, "heights": [1.0, 3.0, 2.0]}, "heights", "(1.0, 3.0, 2.0)", "strictly increasing")


def test_a_dof_below_the_dof_it_hangs_from_is_refused():
    heights = list(TREE10["heights"])
    heights[8] = 8.5  # equipment 9 below storey 3 (9 m)
    _refused({**TREE10, "heights": heights}, "heights", "8.5", "DOF 9 at 8.5 m is not above DOF 3")


def test_attached_to_pointing_forward_is_refused():
    attached = list(TREE10["attached_to"])
    attached[8] = 10
    _refused({**TREE10, "attached_to": attached}, "attached_to", "DOF 9 is attached to 10", "listed before it")


def test_attached_to_out_of_range_is_refused():
    attached = list(TREE10["attached_to"])
    attached[2] = 11
    _refused({**TREE10, "attached_to": attached}, "attached_to", "DOF 3 is attached to 11")
    _refused({**TREE10, "attached_to": attached[:9]}, "attached_to", "10 values")


def test_a_negative_attached_to_is_refused():
    attached = list(TREE10["attached_to"])
    attached[1] = -1
    _refused({**TREE10, "attached_to": attached}, "attached_to[1]", "-1", ">= 0")


def test_equipment_numbers_out_of_range_are_refused():
    _refused({**TREE10, "equipment": [9, 11]}, "equipment", "(9, 11)", "distinct DOF numbers 1 to 10")
    _refused({**TREE10, "equipment": [0]}, "equipment[0]", ">= 1")
    _refused({**TREE10, "equipment": [9, 9]}, "equipment", "distinct")


def test_equipment_on_every_dof_is_refused():
    _refused({**CHAIN3, "equipment": [1, 2, 3]}, "equipment", "at least one DOF to the structure")


def test_dampings_and_damping_ratios_together_are_refused():
    _refused({**CHAIN3, "dampings": [1.0, 1.0, 1.0]}, "damping_ratios", "not both")


def test_damping_ratios_of_the_wrong_count_or_range_are_refused():
    _refused({**CHAIN3, "damping_ratios": [0.02, 0.03]}, "damping_ratios", "one value for every mode, or 3")
    _refused({**CHAIN3, "damping_ratios": [1.2]}, "damping_ratios[0]", "< 1")


def test_per_dof_keys_of_the_wrong_length_are_refused():
    _refused({**CHAIN3, "stiffnesses": [1.0e6, 1.0e6]}, "stiffnesses", "3 values, one per DOF")
    _refused({**CHAIN3, "labels": ["a", "b"]}, "labels", "3 values")


def test_masses_of_an_absurd_spread_are_refused_as_the_unit_check():
    _refused({**CHAIN3, "masses": [3000.0, 3000.0, 1.0e-7]}, "masses", "within a factor 1e+09")


def test_hysteretic_storeys_without_yield_drifts_or_strains_are_refused():
    text = toml_of(CHAIN3) + '[structure.nonlinear]\nmodel = "bilinear"\n'
    with pytest.raises(ConfigError, match=r"\[structure\.nonlinear\.yield_displacements\].*steel_yield_strains"):
        parse_config(text)


def test_hysteretic_storeys_on_a_tree_are_fine():
    text = toml_of(TREE10) + '[structure.nonlinear]\nmodel = "bilinear"\nyield_displacements = ' \
        + repr([0.01] * 10) + "\n"
    es = ESModel.from_spec(parse_config(text).structure)
    springs = es.springs()
    np.testing.assert_allclose(springs.k0, TREE10["stiffnesses"])


def _matrix_file(folder: Path, name: str, a) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    scipy.io.mmwrite(str(folder / name), sp.coo_matrix(np.asarray(a, dtype=float)))
    return name


def _files_spec(tmp_path, **replace):
    spec, _ = write_files_specimen(tmp_path)
    spec["files"].update(replace)
    return spec


def test_a_non_symmetric_stiffness_file_is_refused(tmp_path):
    _, (M, K, C) = write_files_specimen(tmp_path)
    K = K.copy()
    K[0, 1] *= 1.5
    name = _matrix_file(tmp_path, "bad_K.mtx", K)
    _refused(_files_spec(tmp_path, stiffness=name), "files.stiffness", "bad_K.mtx", "K is not symmetric",
             source="files", base_dir=tmp_path)


def test_a_stiffness_file_that_is_not_positive_definite_is_refused(tmp_path):
    _, (M, K, C) = write_files_specimen(tmp_path)
    name = _matrix_file(tmp_path, "free_K.mtx", K - np.diag([K[0, 0] - K[0, 1] - K[0, 2], 0, 0, 0]))
    _refused(_files_spec(tmp_path, stiffness=name), "files.stiffness", "free_K.mtx",
             "symmetric positive definite stiffness matrix K", "not positive definite", source="files",
             base_dir=tmp_path)


def test_a_mass_file_with_a_negative_mass_is_refused(tmp_path):
    name = _matrix_file(tmp_path, "neg_M.mtx", np.diag([1200.0, -1100.0, 1000.0, 60.0]))
    _refused(_files_spec(tmp_path, mass=name), "files.mass", "neg_M.mtx", "positive definite mass matrix M",
             source="files", base_dir=tmp_path)


def test_a_mass_file_that_is_not_diagonal_is_refused(tmp_path):
    M = np.diag([1200.0, 1100.0, 1000.0, 60.0])
    M[0, 1] = M[1, 0] = 10.0
    name = _matrix_file(tmp_path, "full_M.mtx", M)
    _refused(_files_spec(tmp_path, mass=name), "files.mass", "full_M.mtx", "a diagonal mass matrix",
             source="files", base_dir=tmp_path)


def test_a_missing_or_misfit_matrix_file_is_refused(tmp_path):
    _refused(_files_spec(tmp_path, stiffness="nowhere.mtx"), "files.stiffness", "nowhere.mtx", "not found",
             source="files", base_dir=tmp_path)
    name = _matrix_file(tmp_path, "small_K.mtx", np.eye(3))
    _refused(_files_spec(tmp_path, stiffness=name), "files.stiffness", "of 4 x 4 like M", "3 x 3",
             source="files", base_dir=tmp_path)


def test_files_with_heights_of_another_count_are_refused(tmp_path):
    spec = {**_files_spec(tmp_path), "heights": [0.8, 1.6, 2.4]}
    _refused(spec, "heights", "4 values, one per DOF of the matrices", source="files", base_dir=tmp_path)


def test_files_with_a_damping_file_and_damping_ratios_are_refused(tmp_path):
    spec = {**_files_spec(tmp_path), "damping_ratios": [0.02]}
    _refused(spec, "damping_ratios", "not both", source="files", base_dir=tmp_path)


def test_files_without_any_damping_are_refused(tmp_path):
    spec = _files_spec(tmp_path)
    del spec["files"]["damping"]
    _refused(spec, "files.damping", "structure.damping_ratios", source="files", base_dir=tmp_path)


def test_files_with_shear_model_keys_are_refused(tmp_path):
    spec = {**_files_spec(tmp_path), "masses": [1.0, 2.0, 3.0, 4.0]}
    _refused(spec, "masses", "its default", "describes the shear model", source="files", base_dir=tmp_path)


def test_files_with_nonlinear_storeys_are_refused(tmp_path):
    text = toml_of(_files_spec(tmp_path), "files") + '[structure.nonlinear]\nmodel = "bouc-wen"\n'
    with pytest.raises(ConfigError, match=r"\[structure\.nonlinear\.model\].*no storey springs to yield"):
        parse_config(text, base_dir=tmp_path)


def test_files_keys_with_the_shear_source_are_refused(tmp_path):
    _refused({**CHAIN3, "files": {"mass": "m.mtx"}}, "files.mass", "structure.source = 'files'", base_dir=tmp_path)


def test_the_command_line_refuses_a_bad_specimen_in_one_line_with_exit_2(tmp_path):
    from rtdsst.cli.main import main

    attached = list(TREE10["attached_to"])
    attached[8] = 10
    path = tmp_path / "bad.toml"
    path.write_text(toml_of({**TREE10, "attached_to": attached}))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["simulate", str(path), "--system", "es", "--duration", "0.1"])
    assert code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and "[structure.attached_to]" in lines[0] and "Traceback" not in err.getvalue()


def test_files_with_the_emulator_s_nonlinear_specimen_are_refused(tmp_path):
    text = toml_of(_files_spec(tmp_path), "files") + '[emulator]\nspecimen = "nonlinear"\n'
    with pytest.raises(ConfigError, match=r"\[emulator\.specimen\] = 'nonlinear'.*no storey springs"):
        parse_config(text, base_dir=tmp_path)


def test_the_guide_s_examples_load(tmp_path):
    """Every TOML example of docs/model.md §1.1 is a valid description (the files one with its files)."""
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()
    section = text[text.index("### 1.1"):text.index("## 2.")]
    examples = re.findall(r"```toml\n(.*?)```", section, re.S)
    assert len(examples) == 4
    _, (M, K, C) = write_files_specimen(tmp_path)
    for name in ("M", "K", "C"):
        (tmp_path / f"spec_{name}.mtx").rename(tmp_path / f"specimen_{name}.mtx")
    for example in examples:
        es = ESModel.from_spec(parse_config(example, base_dir=tmp_path).structure)
        assert es.n_dofs in (3, 4, 10)
    np.testing.assert_allclose(es.K, K)  # the files example is the last


def test_a_tree_s_yield_drifts_treat_each_equipment_item_as_a_cantilever_over_its_clear_height():
    from rtdsst.models.hysteresis import ASSUMED_EQUIPMENT_HALF_DEPTH as c_e
    from rtdsst.models.hysteresis import ASSUMED_STOREY_HALF_DEPTH as c_s

    eps = 1.7e-3
    text = toml_of({**TREE10, "steel_yield_strains": [eps] * 10}) + '[structure.nonlinear]\nmodel = "bilinear"\n'
    dy = ESModel.from_spec(parse_config(text).structure).yield_displacements()
    # storeys: a fixed-fixed column of 3 m; equipment 9: 0.6 m above storey 3, 10: 0.8 m above the roof
    np.testing.assert_allclose(dy[:8], eps * 3.0**2 / (6 * c_s), rtol=1e-12)
    np.testing.assert_allclose(dy[8:], [eps * 0.6**2 / (3 * c_e), eps * 0.8**2 / (3 * c_e)], rtol=1e-12)
