"""The plugin API: declared constraints, instance guarantees, composition, aliases, configs."""

import subprocess
import sys

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils import check_random_state

import dsbench
from dsbench.api import registry
from dsbench.api.base import EnergyFunction
from dsbench.api.configs import case_params, merge_params
from dsbench.api.params import InvalidParameterError
from dsbench.api.registry import validate_spec
from dsbench.api.specs import format_spec, parse_method_spec
from dsbench.models.clf import CLFCorrectedDS
from dsbench.models.gpr import EquilibriumGPR
from dsbench.plugins.clf_dm import CLFDM, rho_clf_dm
from dsbench.plugins.neum import NEUMEnergy, NEUMLearner
from dsbench.plugins.wsaqf import WSAQF
from dsbench.study.studies import load_study, study_names


def _one_line_error(name, match, **params):
    with pytest.raises(ValueError, match=match) as info:
        dsbench.get_method(name, **params)
    msg = str(info.value)
    assert "\n" not in msg
    return msg


# --- 1. declared constraints -------------------------------------------------------------------
def test_constraints_reject_bad_types_and_values_in_one_line():
    msg = _one_line_error("neum-energy", "'d_H' parameter of NEUMEnergy must be an int in the range "
                          r"\[1, inf\). Got 'abc' instead", d_H="abc")
    assert msg.startswith("method 'neum-energy': ")
    _one_line_error("linear", r"'margin' parameter of LinearDS must be a float in the range \(0.0, inf\)"
                    r". Got -1 instead", margin=-1)
    _one_line_error("neum-energy", "'beta'.*Got nan", beta=float("nan"))
    _one_line_error("neum-energy", "'approach'.*among", approach=3)
    _one_line_error("wsaqf", "'objective'.*among", objective="mse")


def test_a_nested_bad_value_names_the_component():
    name, params = parse_method_spec("clf-dm[energy=neum-energy,energy__d_H=abc]")
    with pytest.raises(ValueError, match="^method 'clf-dm': energy: The 'd_H' parameter of NEUMEnergy"):
        validate_spec(name, params)
    with pytest.raises(ValueError, match="'gamma' parameter of NEUMLearner must be a float"):
        validate_spec(*parse_method_spec("neum[gamma=abc]"))
    assert validate_spec(*parse_method_spec("neum[gamma=3,energy__d_H=4]")) is None


def test_rules_across_parameters_are_checked_too():
    _one_line_error("neum-energy", "'solver'.*for approach 2. Got 'cvxopt'", solver="cvxopt")
    dsbench.get_method("neum-energy", approach=1, solver="cvxopt")  # valid for approach 1
    _one_line_error("neum-energy", "'omega_bounds'.*0 < low < high. Got", omega_bounds=(1.0, 0.5))
    _one_line_error("icnn-energy", "'hidden'.*positive integer layer sizes", hidden=(16, 0))


def test_an_unknown_name_is_refused_with_the_nested_form_suggested():
    with pytest.raises(ValueError, match=r"no hyperparameter d_H \(did you mean energy__d_H\?\)"):
        dsbench.get_method("neum", d_H=10)
    with pytest.raises(ValueError, match="component energy .*no hyperparameter bogus"):
        dsbench.get_method("clf-dm", energy__bogus=1)
    with pytest.raises(ValueError, match="rho0 is not an estimator-valued hyperparameter"):
        dsbench.get_method("clf-dm", rho0__x=1)
    with pytest.raises(ValueError, match="must be an energy plugin .*not the learner 'linear'"):
        dsbench.get_method("clf-dm", energy="linear")


def test_fit_validates_before_any_work():
    demos = dsbench.load_case("TinySpiral2D", "all-demos")
    with pytest.raises(InvalidParameterError, match="'d_H' parameter of NEUMEnergy"):
        NEUMEnergy(d_H=0).fit(demos)  # built directly, not through get_method
    with pytest.raises(InvalidParameterError, match="^energy: The 'n_starts' parameter of WSAQF"):
        CLFDM(energy=WSAQF(n_starts=0)).fit(demos)


def test_spec_values_in_exponent_form_are_numbers():
    assert parse_method_spec("neum-energy[eps=1e-10,L2=1.0e-6,d_H=3]")[1] == {
        "eps": 1e-10, "L2": 1e-6, "d_H": 3}


def test_the_cli_rejects_a_bad_value_before_any_job(tmp_path):
    args = ["run", "--methods", "linear[margin=-1]", "--cases", "Snake", "--cache", str(tmp_path / "c"),
            "--out", str(tmp_path / "r.csv")]
    out = subprocess.run([sys.executable, "-m", "dsbench", *args], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2
    assert "'margin' parameter of LinearDS" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.csv").exists()


# --- 2. guarantees belong to the instance -----------------------------------------------------
def test_clf_dm_over_gmr_claims_no_stability():
    assert dsbench.get_method("clf-dm").guarantees == {"equilibrium_at_goal", "globally_stable"}
    assert dsbench.get_method("clf-dm", original="gmr").guarantees == frozenset()
    assert dsbench.method_info("clf-dm").guarantees == {"equilibrium_at_goal", "globally_stable"}


def test_a_learner_claims_what_its_energy_allows():
    # NILC is positive only at sampled points: the correction then certifies f(0) = 0 only
    assert dsbench.get_method("clf-dm", energy="nilc-energy").guarantees == {"equilibrium_at_goal"}
    assert dsbench.get_method("tau-seds", energy="nilc-energy").guarantees == frozenset()
    assert dsbench.get_method("tau-seds").guarantees == {"equilibrium_at_goal", "globally_stable"}
    # eq. (59)'s constant bound does not vanish at 0: f(0) = 0 then needs grad V(0) = 0
    assert dsbench.get_method("neum", rho="constant").guarantees == {"equilibrium_at_goal",
                                                                      "globally_stable"}
    assert dsbench.get_method("neum", rho="constant", energy="nilc-energy").guarantees == frozenset()
    assert dsbench.get_method("neum", energy="nilc-energy").guarantees == {"equilibrium_at_goal"}


def test_a_class_attribute_guarantees_is_read_as_the_default():
    @registry.register("test-old-style")
    class OldStyle(EnergyFunction):
        guarantees = frozenset({"zero_at_goal"})

    try:
        assert OldStyle.default_guarantees == {"zero_at_goal"}
        assert OldStyle().guarantees == {"zero_at_goal"}
        assert dsbench.method_info("test-old-style").guarantees == {"zero_at_goal"}
    finally:
        registry.unregister("test-old-style")


# --- 3. composition by estimator-valued parameters ---------------------------------------------
def test_nested_params_round_trip_through_get_params_set_params_clone_and_specs():
    m = dsbench.get_method("clf-dm", energy=dsbench.get_method("neum-energy", d_H=4))
    deep = m.get_params(deep=True)
    assert deep["energy__d_H"] == 4 and isinstance(deep["energy"], NEUMEnergy)
    m.set_params(energy__d_H=6, rho0=0.5)
    assert m.energy.d_H == 6 and m.rho0 == 0.5
    c = clone(m)
    assert c.energy is not m.energy and c.get_params(deep=True)["energy__d_H"] == 6
    spec = format_spec("clf-dm", {"energy": "neum-energy", "energy__d_H": 6, "rho0": 0.5})
    assert spec == "clf-dm[energy=neum-energy,energy__d_H=6,rho0=0.5]"
    s = dsbench.get_method(*parse_method_spec(spec)[:1], **parse_method_spec(spec)[1])
    assert repr(s) == repr(m)
    # set_params on a component still at None builds the default first
    bare = NEUMLearner()
    assert bare.energy is None and bare.set_params(energy__d_H=3).energy.d_H == 3
    assert isinstance(bare.energy, NEUMEnergy) and bare.energy.beta == NEUMEnergy().beta


def test_get_method_copies_a_given_component():
    e = NEUMEnergy(d_H=4)
    m = dsbench.get_method("clf-dm", energy=e, energy__d_H=7)
    assert e.d_H == 4 and m.energy.d_H == 7


def test_defaults_are_the_components_a_learner_had_before():
    assert repr(dsbench.get_method("clf-dm").energy) == repr(WSAQF(beta=10.0))  # the paper's beta
    assert repr(dsbench.get_method("neum").energy) == repr(NEUMEnergy())
    fdm = dsbench.get_method("fdm-ds").energy
    assert (fdm.source, fdm.samples) == ("exponential", "ds")
    assert dsbench.get_method("icnn-ds").energy.objective == "own"


def test_the_composed_learner_equals_the_hand_built_one():
    demos = dsbench.load_case("TinySpiral2D", "all-demos")
    composed = dsbench.get_method("clf-dm", energy="neum-energy", energy__d_H=4, energy__maxiter=60,
                                  gpr_max_points=150, kappa0=50.0, random_state=0).fit(demos)
    # by hand: the learner's seed draws the energy's and the GPR's seeds, in this order
    seed_e, seed_o = (int(s) for s in check_random_state(0).randint(0, 2**31 - 1, size=2))
    energy = NEUMEnergy(d_H=4, maxiter=60, random_state=seed_e).fit(demos)
    X, Y = demos.ds_data()
    gpr = EquilibriumGPR(noise_factor=0.5, max_points=150, random_state=seed_o).fit(X, Y)
    by_hand = CLFCorrectedDS(gpr, energy, rho_clf_dm(1.0, 50.0))
    P = np.random.default_rng(0).uniform(*demos.box(2.0), size=(200, demos.d))
    np.testing.assert_array_equal(composed.velocity(P), by_hand.velocity(P))
    np.testing.assert_array_equal(composed.energy_.energy(P), energy.energy(P))
    # the instance form of the same spec gives the same numbers
    inst = dsbench.get_method("clf-dm", energy=NEUMEnergy(d_H=4, maxiter=60), gpr_max_points=150,
                              kappa0=50.0, random_state=0).fit(demos)
    np.testing.assert_array_equal(inst.velocity(P), composed.velocity(P))


# --- 4. names and aliases ----------------------------------------------------------------------
def test_aliases_resolve_to_the_renamed_plugins():
    for old, new in [("neum", "neum-ds"), ("icnn", "icnn-energy"), ("fdm", "fdm-energy"),
                     ("nilc", "nilc-energy")]:
        assert dsbench.method_info(old).name == new and old in dsbench.method_info(new).aliases
        assert type(dsbench.get_method(old)) is dsbench.method_info(new).cls
    names = [m.name for m in dsbench.methods()]
    assert "neum" not in names and len(names) == len(set(names))
    energies = {m.name for m in dsbench.methods("energy")}
    learners = {m.name for m in dsbench.methods("learner")}
    for base in ("neum", "icnn", "fdm", "nilc"):  # the naming rule
        assert f"{base}-energy" in energies and f"{base}-ds" in learners


def test_an_alias_cannot_take_another_plugins_name():
    with pytest.raises(ValueError, match="alias 'linear' already names"):
        @registry.register("test-alias", aliases=("linear",))
        class A(EnergyFunction):
            pass
    assert dsbench.method_info("linear").kind == "learner"


def test_a_study_naming_an_alias_builds_the_same_method():
    study = load_study("table1")
    row_job = study.jobs()[0][1]
    assert row_job.method == "neum-ds"
    old = dsbench.get_method("neum", **row_job.param_dict)
    assert repr(old) == repr(dsbench.get_method(row_job.method, **row_job.param_dict))


# --- 5. configs: one switch for the Python API and the CLI --------------------------------------
def test_get_method_with_a_case_applies_the_configs():
    assert dsbench.get_method("neum", case="Snake").energy.d_H == 10
    assert dsbench.get_method("neum", case="Line").energy.d_H == 2
    assert dsbench.get_method("neum").energy.d_H == NEUMEnergy().d_H  # class defaults without a case
    assert dsbench.get_method("neum", case="Line", energy__d_H=5).energy.d_H == 5  # given wins
    assert dsbench.get_method("clf-dm", case="Joint7D").rho0 == 0.3
    assert dsbench.get_method("tau-seds", case="Leaf_1").energy.l2 == 1e-2  # a selected per-case value
    assert dsbench.get_method("tau-seds", case="Snake").energy.l2 == 1e-3  # the default
    assert dsbench.get_method("tau-seds", case="Leaf_2").energy.l2 == 1e-2  # selected, formerly 1e-3
    # replacing the component drops the config's nested values for the one it replaces
    swapped = dsbench.get_method("neum", case="Snake", energy="wsaqf")
    assert repr(swapped.energy) == repr(WSAQF())


def test_configs_are_keyed_by_registry_name_and_aliases_find_them():
    assert case_params("neum", "Snake") == case_params("neum-ds", "Snake") == {
        "energy": "neum-energy", "energy__d_H": 10, "energy__beta": 1.0}
    assert merge_params({"energy": "wsaqf", "energy__beta": 10.0, "rho0": 1.0}, {"energy": "nilc"}) == {
        "energy": "nilc", "rho0": 1.0}
    assert merge_params({"energy__beta": 10.0}, {"energy__l2": 0.1}) == {"energy__beta": 10.0,
                                                                           "energy__l2": 0.1}


def test_every_committed_study_and_config_builds_a_valid_method():
    for name in study_names():
        for _, job in load_study(name).jobs():
            validate_spec(job.method, job.param_dict)
    rows = load_study("composition").rows
    assert {r.params.get("energy") for r in rows} - {None} == {
        m.name for m in dsbench.methods("energy")}  # every energy plugin, under one correction
