"""The ROS34PW2 integrator of SMC-PD: its stiff Jacobian against finite differences, its linear
solve against a dense one, and the stiff rates against the closed loop's eigenvalues."""

import numpy as np

from hiform.engine import rosw
from hiform.engine.bundles import Tree
from hiform._laws import LAW_CODES
from hiform.control.smc_pd import SmcPd, smc_pd_law, smc_pd_thrust_gradient
from hiform.formation import paper_formation
from hiform.params import PAPER_PARAMS
from hiform.simulation import closed_loop_problem

RNG = np.random.default_rng(7)


def _law_thrust(x, c, sp, spdot, cp):
    u, cdot, aux = np.zeros(4), np.zeros(2), np.zeros(5)
    smc_pd_law(0.0, x, c, sp, spdot, np.zeros(3), cp, u, cdot, aux)
    return u[0], aux


def _layer_state(cp):
    """A non-hover state (angles, speeds) inside the thrust's boundary layer."""
    for _ in range(1000):
        x = np.zeros(12)
        x[0:3] = RNG.normal(0, 0.5, 3)
        x[3:6] = RNG.normal(0, 0.2, 3)
        x[6:9] = RNG.normal(0, 0.15, 3)
        x[9:12] = RNG.normal(0, 1.0, 3)
        sp = x[9:12] + RNG.normal(0, 0.01, 3)
        spdot = RNG.normal(0, 0.2, 3)
        # put s_T inside the layer by choosing the setpoint's z velocity
        _, aux = _law_thrust(x, np.zeros(2), sp, spdot, cp)
        if abs(aux[0]) < 0.5 * cp[16]:
            return x, sp, spdot
        spdot[2] += aux[0] / cp[5]  # s_T = ... - z_D spdot_z: move s_T towards 0
        _, aux = _law_thrust(x, np.zeros(2), sp, spdot, cp)
        if abs(aux[0]) < 0.5 * cp[16]:
            return x, sp, spdot
    raise AssertionError("no state in the boundary layer found")


def test_thrust_gradient_is_the_switching_terms_jacobian():
    # Inside the layer u_T = uhat_T - K m/cc s_T/beta. The gradient the integrator uses is that of
    # the switching term; uhat_T's own slope (-m c_T/cc zdot, 13.7 1/s) is left explicit. So the
    # finite-difference Jacobian of u_T minus the gradient is uhat_T's Jacobian: small next to
    # the gradient (|K m (1 + z_D)/beta| ~ 2e3 on the vz entry), and exactly zero on Z and sp.
    cp = SmcPd().parameters(paper_formation())[5]  # level 3
    for _ in range(5):
        x, sp, spdot = _layer_state(cp)
        _, aux = _law_thrust(x, np.zeros(2), sp, spdot, cp)
        gx, gsp, gspd = np.zeros(14), np.zeros(3), np.zeros(3)
        assert smc_pd_thrust_gradient(0.0, x, np.zeros(2), sp, spdot, np.zeros(3), cp, aux, gx,
                                      gsp, gspd)
        eps = 1e-7
        fd = np.zeros(12)
        for k in range(12):
            xp, xm = x.copy(), x.copy()
            xp[k] += eps
            xm[k] -= eps
            fd[k] = (_law_thrust(xp, np.zeros(2), sp, spdot, cp)[0]
                     - _law_thrust(xm, np.zeros(2), sp, spdot, cp)[0]) / (2 * eps)
        scale = abs(gx[2])
        assert scale > 1e3
        # The uhat_T remainder, at most m c_T/cc (~14) times the speed/angle sensitivities.
        assert np.abs(fd - gx[:12]).max() < 0.02 * scale, (fd, gx)
        assert abs(fd[11] - gx[11]) < 1e-6 * scale
        for k, (grad, arg) in enumerate(((gsp, sp), (gspd, spdot))):
            for j in range(3):
                ap, am = arg.copy(), arg.copy()
                ap[j] += eps
                am[j] -= eps
                args_p = (sp, ap) if k else (ap, spdot)
                args_m = (sp, am) if k else (am, spdot)
                d = (_law_thrust(x, np.zeros(2), *args_p, cp)[0]
                     - _law_thrust(x, np.zeros(2), *args_m, cp)[0]) / (2 * eps)
                tol = 0.02 * scale if (k == 1 and j == 2) else 1e-6 * scale
                assert abs(d - grad[j]) < tol, (k, j, d, grad[j])


def test_saturated_thrust_has_no_gradient():
    cp = SmcPd().parameters(paper_formation())[0]
    x = np.zeros(12)
    sp = np.array([0.0, 0.0, 5.0])  # 5 m below the setpoint: s_T far outside the layer
    _, aux = _law_thrust(x, np.zeros(2), sp, np.zeros(3), cp)
    assert abs(aux[0]) > cp[16]
    assert not smc_pd_thrust_gradient(0.0, x, np.zeros(2), sp, np.zeros(3), np.zeros(3), cp, aux,
                                      np.zeros(14), np.zeros(3), np.zeros(3))


def _dense_stiff_jacobian(leader, z, RA, RG, RC):
    n, ns = z.shape
    J = np.zeros((n * ns, n * ns))
    for i in range(n):
        if RA[i] != 0.0:
            J[i * ns + 2, i * ns:(i + 1) * ns] = RA[i] * RG[i]
            if leader[i] >= 0:
                ld = leader[i]
                J[i * ns + 2, ld * ns:(ld + 1) * ns] = RA[i] * RC[i]
    return J


def test_rosw_solve_and_stage_rhs_match_dense_algebra():
    form = paper_formation()
    n, ns = form.n_drones, 14
    leader = np.asarray(form.leader, dtype=np.int64)
    order = np.asarray(form.order, dtype=np.int64)
    z = RNG.normal(0, 0.3, (n, ns))
    RA = RNG.normal(0, 1.0, n)
    RA[3] = 0.0  # a saturated drone
    RG = RNG.normal(0, 30.0, (n, ns))
    RC = RNG.normal(0, 30.0, (n, ns))
    V = RNG.normal(0, 1.0, (n, ns))
    h, gh = 0.01, 0.01 * rosw.ROSW_GAMMA
    K = np.zeros((n, ns))
    rw = rosw.rosw_work(n, ns)
    rw.RA[:], rw.RG[:], rw.RC[:] = RA, RG, RC
    tree = Tree(order, leader, np.zeros(n, np.int64), np.zeros((n, 3)), np.zeros((n, 3)))
    rosw.rosw_solve(tree, rw, gh, V, K)
    J = _dense_stiff_jacobian(leader, z, RA, RG, RC)
    W = np.eye(n * ns) - gh * J
    np.testing.assert_allclose(W @ K.ravel(), V.ravel(), rtol=0, atol=1e-12)
    F, S, out = RNG.normal(0, 1, (n, ns)), RNG.normal(0, 1, (n, ns)), np.zeros((n, ns))
    rosw.rosw_stage_rhs(tree, rw, h, F, S, out)
    np.testing.assert_allclose(out.ravel(), h * F.ravel() + h * J @ S.ravel(), rtol=0, atol=1e-12)


def test_coupling_row_is_the_world_velocity_jacobian():
    # RC = gsp on the leader's position + gspd . d(world velocity)/d(leader state).
    z = RNG.normal(0, 0.4, (2, 14))
    RSP, RSPD = RNG.normal(0, 1, (2, 3)), RNG.normal(0, 1, (2, 3))
    RC = np.zeros((2, 14))
    rosw.coupling_row(z, 0, 1, RSP, RSPD, RC)
    from hiform.dynamics import world_velocity

    eps = 1e-7
    for k in range(14):
        zp, zm = z[0].copy(), z[0].copy()
        zp[k] += eps
        zm[k] -= eps
        d = RSPD[1] @ (world_velocity(zp[:12]) - world_velocity(zm[:12])) / (2 * eps)
        if 9 <= k < 12:
            d += RSP[1, k - 9]
        assert abs(RC[1, k] - d) < 1e-6, (k, RC[1, k], d)


def test_stiff_rate_is_the_closed_loops_fastest_pole():
    # The rank-one rate at hover plus uhat_T's own c_T = 13.72 1/s (left explicit) is the
    # fastest eigenvalue of the drone's closed-loop Jacobian (finite differences, in the
    # boundary layer) to 0.5 %: 774 vs 772 1/s on the leader, 2762 vs 2759 on levels 3-4.
    prob = closed_loop_problem(paper_formation(), "smc-pd", "step")
    p = prob.plant
    rates = rosw.stiff_rates(LAW_CODES[1], prob.cp, p.params, p.thrust_gain, 14, 5)
    for i in range(prob.cp.shape[0]):
        J = prob.own_jacobian(prob.cp[i], PAPER_PARAMS.as_array())
        fastest = np.abs(np.linalg.eigvals(J)).max()
        assert abs(rates[i] + SmcPd().c[0] - fastest) < 0.005 * fastest, (i, rates[i], fastest)
    assert 2e3 < rates.max() < 4e3
    # LQR-I has no stiff thrust gradient.
    lqr = closed_loop_problem(paper_formation(), "lqr-i", "step")
    assert not rosw.stiff_rates(LAW_CODES[0], lqr.cp, p.params, p.thrust_gain, 16, 1).any()


def test_tree_ids_name_each_drones_root():
    # A random forest (each drone's leader among the drones before it, some roots), a chain of
    # 1,000 (depth 999: ten pointer-jumping passes) and the paper's tree, against a walk up.
    leader = np.array([-1 if i == 0 or RNG.random() < 0.1 else RNG.integers(0, i) for i in range(300)])
    for ld in (leader, np.arange(-1, 999), np.asarray(paper_formation().leader)):
        roots = np.array([i if ld[i] < 0 else _walk_up(ld, i) for i in range(len(ld))])
        assert np.array_equal(rosw.tree_ids(ld), roots)


def _walk_up(leader, i):
    while leader[i] >= 0:
        i = leader[i]
    return i
