"""Parity with numbers the NEUM authors' code gives on Snake under the paper protocol.

The authors' values: their energy with seed 5 reaches E1 = 0.0541 +- 0.0312 and
E2 = 0.1654 +- 0.0149 (mean +- std over the 6 demos); their GPR original DS alone (no correction)
scores SEA = 141.6 mm^2. Both runs use the Table I setting: the paper protocol and the
hyperparameters of dsbench/resources/configs/*.yaml for Snake (d_H = 10, beta = 1). Measured
here (docs/neum.md): the energy's parity is asserted over six starts (the test says why), the
GPR's SEA 141.55 within 2 % (-0.04 %).
"""

import numpy as np
import pytest

from dsbench import get_method, load_case, metrics, rollout
from dsbench.models.gpr import EquilibriumGPR
from dsbench.study.configs import case_params

pytestmark = pytest.mark.slow

AUTHORS_E1 = (0.0541, 0.0312)
AUTHORS_E2 = (0.1654, 0.0149)
AUTHORS_J = -0.6469
AUTHORS_GPR_SEA = 141.6


@pytest.fixture(scope="module")
def snake():
    return load_case("Snake", protocol="paper")


@pytest.fixture(scope="module")
def energies(snake):
    """``neum-energy`` fitted with the Table I settings from the authors' initial values
    (``random_state=5``) and from five others; per fit (objective, E1 per demo, E2 per demo)."""
    out = {}
    for seed in (5, 0, 1, 2, 3, 4):
        energy = get_method("neum-energy", **case_params("neum-energy", "Snake"), random_state=seed)
        assert energy.get_params()["d_H"] == 10 and energy.get_params()["beta"] == 1.0
        energy.fit(snake)
        # E1, E2 on each demo's own samples and velocities, as the harness scores them (eq. 58)
        e1 = np.array([metrics.e1(energy, tr.pos, tr.vel) for tr in snake.trajectories])
        e2 = np.array([metrics.e2(energy, tr.pos, tr.vel) for tr in snake.trajectories])
        assert len(e1) == len(e2) == 6
        out[seed] = (energy.fit_info_["objective"], e1, e2)
    return out


def test_neum_energy_reaches_the_authors_objective_and_e1_e2(energies):
    """Approach 2 is not convex, and which local optimum a start ends in depends on the last bits
    of the arithmetic: from the authors' own initial values (seed 5) this code reached objective
    -0.6483, E1 0.0544, E2 0.1622 on an Intel Xeon (AVX-512), and -0.6363, 0.0546, 0.1873 on an AMD
    EPYC (AVX2). So the parity asserted is of fits, not of one start: over the six starts the best
    objective is at least as low as the authors' (AMD: -0.6614, seed 4), and the fit whose objective
    is nearest theirs has their E1 and E2 within 5 % (AMD: seed 0, -0.6505, E1 -2.2 %, E2 -3.6 %)."""
    objective = np.array([j for j, _, _ in energies.values()])
    e1 = np.array([a.mean() for _, a, _ in energies.values()])
    e2 = np.array([b.mean() for _, _, b in energies.values()])
    assert objective.min() <= AUTHORS_J
    nearest = int(np.argmin(np.abs(objective - AUTHORS_J)))
    assert abs(objective[nearest] - AUTHORS_J) <= 0.01 * abs(AUTHORS_J), objective
    assert e1[nearest] == pytest.approx(AUTHORS_E1[0], rel=0.05)
    assert e2[nearest] == pytest.approx(AUTHORS_E2[0], rel=0.05)


class _OriginalDS:
    """The GPR original DS o(x) as a learner, so the harness's rollout integrates it alone."""

    def __init__(self, gp):
        self.gp = gp

    def velocity(self, X):
        return self.gp.predict(X)


def test_gpr_original_ds_alone_matches_the_authors_sea(snake):
    # the PA's original DS exactly as the neum learner builds it for Table I (its gpr_* settings);
    # at these settings (no subset, no restarts) the GPR does not depend on the seed
    pa = get_method("neum", **case_params("neum", "Snake")).get_params()
    gp = EquilibriumGPR(noise_factor=pa["gpr_noise_factor"], max_points=pa["gpr_max_points"],
                        ard=pa["gpr_ard"], random_state=0).fit(*snake.ds_data())
    sea = []
    for tr in snake.trajectories:
        rep = rollout(_OriginalDS(gp), tr.pos[0], tr.dt, tr.T - 1).path[:, 0]
        sea.append(metrics.sea(rep, tr.pos))
    assert len(sea) == 6
    assert np.mean(sea) == pytest.approx(AUTHORS_GPR_SEA, rel=0.02)  # measured 141.55 (-0.04 %)
