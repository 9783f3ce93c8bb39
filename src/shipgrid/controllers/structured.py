"""Block-structured condensing: the SQP's preparation phase stage by stage, in dense blocks.

The same condensed, scaled QP as :func:`~shipgrid.controllers.rti.condensing_function` (the
equations are in :mod:`shipgrid.controllers.rti`), computed stage by stage in dense blocks
instead of as one symbolic expression of the whole horizon. The symbolic form grows with
the square of the horizon and the product of the state, lifted and input sizes: on a zonal
network it is megabytes of C, too large to be worth compiling, and runs on CasADi's
virtual machine. Here one CasADi function of one stage — its residuals and their
derivatives, :func:`stage_blocks` of the OCP's
:attr:`~shipgrid.controllers.ocp.OCP.stage_function` — is mapped over the stages (small
enough to compile in seconds, and one stage's code serves all), and the rest is batched
NumPy (LAPACK, BLAS) over the stages.

With stage j's variables split into s_j = [x_j, v_j] (stage), q_j = [u_j, s_j] (free) and
l_j = a_j (lifted), and its rows into the local rows (the load equations), the gap-closing
rows s_{j+1} − F_j = 0, its inequality rows and (stage 0) the initial-value rows::

    1. lifted, every stage at once (one batched LU):
           Δl_j = a_l,j + L_s,j Δs_j + L_q,j Δq_j,
           [L_s, L_q, a_l]_j = −J_ll,j⁻¹ [J_ls, J_lq, g_l]_j
    2. the stage's rows with Δl_j eliminated (one batched product):
           Δs_{j+1} = −(Â_j Δs_j + B̂_j Δq_j + ĝ_j),   C_j Δs_j + D_j Δq_j + e_j (inequalities)
    3. the stage recursion on y_j = [Δs_j; Δq_j; 1] = Y_j [Δq; Δx̂; 1] (one product a stage):
           Y_0 = [−G_x̂ Δx̂ − g_0; E_0; 1],   Δs_{j+1} = −[Â_j B̂_j ĝ_j] Y_j
    4. the cost, ½ Σ_j y_jᵀ H̃_j y_j with H̃_j the stage cost's Hessian in (s_j, q_j) and its
       gradient ∇_j in the last row and column (the cost is quadratic and free of l_j), on
       the rows P of Y_j where the Hessian is nonzero (bus voltages, inputs, slacks):
           [H_c g_c G_x] = rows q of Σ_j Y_j[P]ᵀ H_j[P, P] Y_j[P],   g_c += Σ_j Y_jᵀ ∇_j
       (one product over all stages), and the rows [C_j D_j e_j] Y_j on the columns the
       inequality rows involve (one batched product).

g_0 and G_x̂ are the residual and the measured state's coefficients in the initial-value rows
x_0 − x̂ = 0, v_0 − [u₋, x̂_ramped] = 0, E_0 selects q_0 from Δq; G_x and the x̂ columns of
the rows and of Y give the derivatives of the QP's vectors in x̂ that the feedback phase
applies (the real-time iteration's split). The scaling is that of
:mod:`~shipgrid.controllers.rti`, the outputs are :data:`~shipgrid.controllers.rti.PREPARED`
with the sparsities of :attr:`StructuredCondensing.sparsities` (the expansion's L_s and L_q
block diagonal by stage), so one feedback phase serves both condensings. The stage function
writes its blocks straight into the arrays that NumPy then works on.

The stage function and the lifted elimination cost time linear in the horizon; the
condensed QP itself O(N_p²) (its Hessian has N_p² blocks), as any dense condensing; the
flops of one preparation are :attr:`StructuredCondensing.flops`.
"""

from __future__ import annotations

from typing import NamedTuple

import casadi as ca
import numpy as np

from ..arrays import FloatArray, IntArray
from .evaluation import BufferedFunction
from .ocp import OCP
from .rti import free_variables, operation_count


def _block_diagonal(blocks: int, rows: int, cols: int, n_rows: int, n_cols: int) -> ca.Sparsity:
    """``blocks`` dense rows × cols blocks on the diagonal of an n_rows × n_cols matrix."""
    r: list[int] = []
    c: list[int] = []
    for j in range(blocks):
        for k in range(cols):
            r += range(j * rows, (j + 1) * rows)
            c += [j * cols + k] * rows
    return ca.Sparsity.triplet(n_rows, n_cols, r, c)


def _constant(expr: ca.SX, args: ca.SX) -> bool:
    return not ca.depends_on(expr, args)


def _used(block: ca.SX, axis: int) -> IntArray:
    """The rows (``axis`` 1) or columns (``axis`` 0) of ``block`` with a structural nonzero."""
    r, c = block.sparsity().get_triplet()
    return np.unique(np.asarray(c if axis == 0 else r, int))


class StageBlocks(NamedTuple):
    """One stage's residuals and derivatives, laid out as dense blocks (:func:`stage_blocks`).

    Attributes
    ----------
    function
        ``sqp_stage(z, z_next, d, weights) -> blocks``: the blocks of :attr:`shapes`, each
        dense and row-major, one after the other (constants and structural zeros included,
        so that the output is the blocks' memory).
    shapes
        The blocks' shapes by name: ``loc``, ``gap``, ``ineq``, ``hes``, ``grad``, in that
        order in ``blocks``.
    curvature
        The entries of (s, q) on which the cost has curvature: ``hes`` is the cost's Hessian
        on those rows and columns (its other rows and columns are zero).
    columns
        The columns of [s, q, 1] that the inequality rows involve: ``ineq`` holds those
        columns only, or all of them and the lifted ones (``lifted``) if the inequality rows
        involve the lifted variables.
    lifted
        Whether the inequality rows involve the lifted variables.
    """

    function: ca.Function
    shapes: dict[str, tuple[int, int]]
    curvature: IntArray
    columns: IntArray
    lifted: bool


def stage_blocks(ocp: OCP) -> StageBlocks:
    """One stage's residuals and derivatives in dense blocks (from ``ocp.stage_function``).

    With z = [x, v, u, a, s] the stage's block of w, its parts s = [x, v], q = [u, s] and
    l = a, and z_next the next stage's block (its first entries s_next), k = n_s + n_q + 1::

        loc  = [∂local/∂l  ∂local/∂s  ∂local/∂q  local]           (n_l × (n_l + k))
        gap  = [∂r/∂s  ∂r/∂q  r  ∂r/∂l],  r = s_next − F(z)         (n_s × (k + n_l))
        ineq = [∂c/∂s  ∂c/∂q  c][:, columns]                        (m × |columns|)
               ([∂c/∂s  ∂c/∂q  c  ∂c/∂l] if c involves l)
        hes  = ∇²_(s,q) cost [curvature, curvature],  grad = ∇_(s,q) costᵀ

    The inequality rows (load limits, the soft voltage band) read a few states and free
    variables, and the cost's curvature lies on a few of them (bus voltages, inputs): the
    blocks keep only those, which the condensing's products then skip.

    Raises
    ------
    ValueError
        If the gap-closing rows do not read s_next − F(z) = 0, another row involves the next
        stage, the cost involves the lifted variables or is not quadratic, or the lifted
        variables have other than one row each.
    """
    lay = ocp.layout
    ns, nl = lay.nx + lay.nv, lay.nz
    z = ca.SX.sym("z", lay.stage)
    z_next = ca.SX.sym("z_next", lay.stage)
    d = ca.SX.sym("d", ocp.model.nd)
    weights = ca.SX.sym("weights", 3)
    gap, local, ineq, cost = ocp.stage_function(z, z_next[:ns], d, weights)
    zs = z[:ns]
    zq = ca.vertcat(z[ns:ns + lay.nu], z[ns + lay.nu + nl:])
    zl = z[ns + lay.nu:ns + lay.nu + nl]
    if (not _constant(ca.jacobian(gap, z_next), ca.vertcat(z, z_next, d, weights))
            or np.any(np.asarray(ca.evalf(ca.densify(ca.jacobian(gap, z_next))))
                      != np.eye(ns, lay.stage))):
        raise ValueError("the gap-closing rows must read s_next − F(z) = 0: the structured "
                         "condensing cannot condense this OCP")
    if ca.depends_on(ca.vertcat(local, ineq, cost), z_next):
        raise ValueError("a row or the cost of a stage involves the next stage: the "
                         "structured condensing cannot condense this OCP")
    if ca.depends_on(cost, zl) or local.numel() != nl:
        raise ValueError("the structured condensing needs a cost in the stage and free "
                         "variables and one equation per lifted variable")
    zsq = ca.vertcat(zs, zq)
    hess, grad = ca.hessian(cost, zsq)
    if ca.depends_on(hess, z):
        raise ValueError("the cost is not quadratic: the Gauss–Newton SQP needs a quadratic "
                         "cost")
    curvature = _used(hess, 0)
    ineq_sq = ca.horzcat(ca.jacobian(ineq, zs), ca.jacobian(ineq, zq), ineq)
    ineq_l = ca.jacobian(ineq, zl)
    lifted = ineq_l.nnz() > 0
    columns = np.arange(zsq.numel() + 1) if lifted else _used(ineq_sq, 0)
    blocks = {"loc": ca.horzcat(ca.jacobian(local, zl), ca.jacobian(local, zs),
                                ca.jacobian(local, zq), local),
              "gap": ca.horzcat(ca.jacobian(gap, zs), ca.jacobian(gap, zq), gap,
                                ca.jacobian(gap, zl)),
              "ineq": ca.horzcat(ineq_sq, ineq_l) if lifted else ineq_sq[:, columns.tolist()],
              "hes": hess[curvature.tolist(), curvature.tolist()], "grad": grad.T}
    # each block dense and row-major: vec of the transpose
    flat = ca.vertcat(*(ca.vec(ca.densify(b).T) for b in blocks.values()))
    fn = ca.Function("sqp_stage", [z, z_next, d, weights], [flat],
                     ["z", "z_next", "d", "weights"], ["blocks"])
    return StageBlocks(fn, {name: b.shape for name, b in blocks.items()}, curvature, columns,
                       lifted)


class StructuredCondensing:
    """The preparation phase of :class:`~shipgrid.controllers.sqp.CondensedSQP`, by stage blocks.

    Parameters
    ----------
    ocp
        The problem: its NLP is :attr:`~shipgrid.controllers.ocp.OCP.stage_function` over
        the stages and the initial-value rows, its bounds on the free variables only.
    split
        Also return the QP vectors' derivatives in the measured state (the real-time
        iteration); without, those outputs have no columns.

    Attributes
    ----------
    function
        The CasADi function evaluated at every call (``sqp_linearise``:
        :func:`stage_blocks` mapped over the stages), which code generation may
        compile; :meth:`bind` takes the one to use.
    sparsities
        The sparsity of every output of :data:`~shipgrid.controllers.rti.PREPARED`.
    outputs
        Their nonzeros after a call (column-major), in buffers allocated once.
    inputs
        The arrays it reads, ``"w"`` and ``"p"``, allocated once: :meth:`evaluate` prepares
        at what they hold.
    flops
        Arithmetic operations of one call: those of the stage function times the stages,
        and of the dense block operations (LU 2n³/3, products 2mnk).

    Raises
    ------
    ValueError
        If the OCP does not have that structure (:func:`stage_blocks`), or bounds a
        stage or lifted variable.
    """

    def __init__(self, ocp: OCP, split: bool) -> None:
        self.split = split
        lay, n, m = ocp.layout, ocp.horizon, ocp.model
        ns, nq, nl = lay.nx + lay.nv, lay.nu + lay.ns, lay.nz
        k1 = ns + nq + 1  # y_j = [Δs_j; Δq_j; 1]
        nx = m.nx if split else 0
        self._dims = (n, ns, nq, nl, nx)
        lbw, ubw, lbg, ubg = ocp.bounds
        idx = np.arange(ocp.n_w)
        free = free_variables(ocp)  # [u_j, s_j] stage by stage
        dependent = np.setdiff1d(idx, free)
        if np.any(np.isfinite(lbw[dependent]) | np.isfinite(ubw[dependent])):
            raise ValueError("the structured condensing takes bounds on the free variables "
                             "only (inputs and slacks)")
        stage = stage_blocks(ocp)
        lin = stage.function.map("sqp_linearise", "serial", n, [3], [])
        self.function = lin
        # w and p in buffers that the function reads in place: the stages' blocks z_j and
        # z_{j+1} are two overlapping slices of w padded to N + 1 whole blocks
        self._w = np.zeros((n + 1) * lay.stage)
        self._p = np.zeros(ocp.n_p)
        o = m.nx + ocp.nu
        self._inputs = {"z": self._w[:n * lay.stage], "z_next": self._w[lay.stage:],
                        "d": self._p[o:o + m.nd * n], "weights": self._p[-3:]}
        self.inputs = {"w": self._w[:ocp.n_w], "p": self._p}
        # the initial-value rows: g_0 = s_0 + G_p p + c_0, affine with constant coefficients
        nlp = ocp.nlp
        w_sym, p_sym = nlp["x"], nlp["p"]
        init = nlp["g"][[int(r) for r in np.flatnonzero(ocp.initial_mask)]]
        jw, jp = ca.jacobian(init, w_sym), ca.jacobian(init, p_sym)
        s0 = np.r_[idx[ocp.x_index(0)], idx[ocp.v_index(0)]]
        if (init.numel() != ns or not _constant(ca.vertcat(ca.vec(jw), ca.vec(jp)),
                                                 ca.vertcat(w_sym, p_sym))
                or np.any(np.asarray(ca.evalf(ca.densify(jw)))[:, s0] != np.eye(ns))):
            raise ValueError("the initial-value rows must read s_0 − (x̂, u₋, …) = 0")
        self._gp = np.asarray(ca.evalf(ca.densify(jp)))
        self._c0 = np.asarray(ca.Function("c0", [w_sym, p_sym], [init])(0, 0)).ravel()
        self._s0 = s0
        # the stage blocks, written in place by the function, stage after stage
        shapes = stage.shapes
        sizes = [r * c for r, c in shapes.values()]
        self._blocks = np.zeros((n, sum(sizes)))
        self._results = {"blocks": self._blocks}
        self._call = BufferedFunction(lin, shared=self._inputs, results=self._results)
        ends = np.cumsum(sizes)
        view = {name: self._blocks[:, e - k:e].reshape(n, *shape)
                for (name, shape), k, e in zip(shapes.items(), sizes, ends, strict=True)}
        self._loc, self._gap, self._ineq = view["loc"], view["gap"], view["ineq"]
        self._hes, self._grad = view["hes"], view["grad"]
        self._curvature, self._columns, self._lifted = stage.curvature, stage.columns, stage.lifted
        mi = shapes["ineq"][0]  # inequality rows per stage
        kq = n * nq  # columns of Y: [Δq (n·nq) | Δx̂ (nx) | 1]
        self._kq, self._k = kq, kq + nx + 1
        self._y = np.zeros((n + 1, k1, self._k))
        for j in range(n):
            self._y[j, ns:ns + nq, j * nq:(j + 1) * nq] = np.eye(nq)
        self._y[:, -1, -1] = 1.0
        # the intermediate blocks, allocated once
        nc, ni = len(stage.curvature), len(stage.columns)
        self._sol = np.zeros((n, nl, k1))
        self._red = np.zeros((n, ns, k1))
        self._red_ineq = np.zeros((n, mi, k1)) if stage.lifted else np.zeros((n, 0, k1))
        self._yc = np.zeros((n, nc, self._k))  # the rows of Y_j where the cost has curvature
        # the rows of Y_j the inequality rows read (all of Y_j, unselected, if they read l)
        self._yi = np.zeros((n, 0 if stage.lifted else ni, self._k))
        self._hyy = np.zeros((n, nc, self._k))
        self._gy = np.zeros((n, 1, self._k))
        self._full = np.zeros((kq, self._k))
        self._rows = np.zeros((n, mi, self._k))
        self._x0_cols = -self._gp[:, :m.nx] if split else np.zeros((ns, 0))
        ineq = ocp.inequality_mask
        self._lo, self._hi = lbg[ineq], ubg[ineq]
        self._lbq, self._ubq, self._free = lbw[free], ubw[free], free
        rows_total = n * mi
        ns_all, nl_all = (n + 1) * ns, n * nl
        self.sparsities: dict[str, ca.Sparsity] = {
            "h": ca.Sparsity.dense(kq, kq), "g": ca.Sparsity.dense(kq, 1),
            "a": ca.Sparsity.dense(rows_total, kq), "lba": ca.Sparsity.dense(rows_total, 1),
            "uba": ca.Sparsity.dense(rows_total, 1), "lbx": ca.Sparsity.dense(kq, 1),
            "ubx": ca.Sparsity.dense(kq, 1), "d": ca.Sparsity.dense(kq, 1),
            "zs": ca.Sparsity.dense(ns_all, kq), "z0s": ca.Sparsity.dense(ns_all, 1),
            "al": ca.Sparsity.dense(nl_all, 1),
            "ls": _block_diagonal(n, nl, ns, nl_all, ns_all),
            "lq": _block_diagonal(n, nl, nq, nl_all, kq),
            "gx": ca.Sparsity.dense(kq, nx), "ax": ca.Sparsity.dense(rows_total, nx),
            "z0x": ca.Sparsity.dense(ns_all, nx), "alx": ca.Sparsity(nl_all, nx)}
        self.outputs = {name: np.zeros(sp.nnz()) for name, sp in self.sparsities.items()}
        out = self.outputs
        # views of the (column-major) output buffers in the shapes the blocks are computed in
        self._views = {"h": out["h"].reshape(kq, kq).T, "a": out["a"].reshape(kq, rows_total).T,
                       "zs": out["zs"].reshape(kq, n + 1, ns).transpose(1, 2, 0),
                       "ls": out["ls"].reshape(n, ns, nl).transpose(0, 2, 1),
                       "lq": out["lq"].reshape(n, nq, nl).transpose(0, 2, 1),
                       "gx": out["gx"].reshape(nx, kq).T, "ax": out["ax"].reshape(nx, rows_total).T,
                       "z0x": out["z0x"].reshape(nx, n + 1, ns).transpose(1, 2, 0)}
        lu = n * (2 * nl ** 3 // 3 + 2 * nl * nl * k1)
        lifted_rows = ns + (mi if stage.lifted else 0)
        products = 2 * n * (lifted_rows * nl * k1 + ns * k1 * self._k + mi * ni * self._k
                            + nc * nc * self._k + nc * self._k * kq + (k1 - 1) * self._k)
        self.flops = n * operation_count(stage.function) + lu + products

    def bind(self, function: ca.Function) -> None:
        """Evaluate ``function`` (``sqp_linearise``, compiled or not) at every call."""
        self._call = BufferedFunction(function, shared=self._inputs, results=self._results)

    def __call__(self, w: FloatArray, p: FloatArray) -> None:
        """Prepare the QP at (w̄ = ``w``, ``p``): fill :attr:`outputs`."""
        self.inputs["w"][:] = w
        self._p[:] = p
        self.evaluate()

    def evaluate(self) -> None:
        """Prepare the QP at what :attr:`inputs` hold: fill :attr:`outputs`."""
        n, ns, nq, nl, nx = self._dims
        w, p = self.inputs["w"], self._p
        self._call()
        k1, kq = ns + nq + 1, self._kq
        # 1. the lifted variables of every stage: −[L_s L_q a_l] = J_ll⁻¹ [J_ls J_lq g_l]; the
        # gap-closing rows with them eliminated, negated: red = −[Â B̂ ĝ]
        sol, red, gap = self._sol, self._red, self._gap
        if nl:
            sol[:] = np.linalg.solve(self._loc[:, :, :nl], self._loc[:, :, nl:])
            np.matmul(gap[:, :, k1:], sol, out=red)
            red -= gap[:, :, :k1]
        else:
            np.negative(gap[:, :, :k1], out=red)
        # 3. the stage recursion Δs_{j+1} = −[Â B̂ ĝ]_j y_j from Δs_0 = −g_0 − G_x̂ Δx̂
        y = self._y
        if nx:
            y[0, :ns, kq:kq + nx] = self._x0_cols
        y[0, :ns, -1] = -(w[self._s0] + self._gp @ p + self._c0)
        for j in range(n):
            np.matmul(red[j], y[j], out=y[j + 1, :ns, :])
        # 4. the cost: rows q of Σ_j Y_jᵀ H̃_j Y_j, on the rows of Y_j where the cost has
        # curvature, and the gradient's Σ_j Y_jᵀ ∇_j in the last column; the condensed rows
        # [C_j D_j e_j] Y_j, on the rows of Y_j they read
        ys, yc, hyy, full = y[:n], self._yc, self._hyy, self._full
        np.take(ys, self._curvature, axis=1, out=yc)
        np.matmul(self._hes, yc, out=hyy)
        np.matmul(yc.reshape(-1, self._k)[:, :kq].T, hyy.reshape(-1, self._k), out=full)
        np.matmul(self._grad, ys[:, :k1 - 1, :], out=self._gy)
        full[:, -1] += self._gy[:, 0, :kq].sum(0)
        rows = self._rows
        if self._lifted:
            np.matmul(self._ineq[:, :, k1:], sol, out=self._red_ineq)
            np.subtract(self._ineq[:, :, :k1], self._red_ineq, out=self._red_ineq)
            np.matmul(self._red_ineq, ys, out=rows)
        else:
            np.take(ys, self._columns, axis=1, out=self._yi)
            np.matmul(self._ineq, self._yi, out=rows)
        self._scale(full, rows.reshape(-1, self._k), w)

    def _scale(self, full: FloatArray, rows: FloatArray, w: FloatArray) -> None:
        """The Ruiz-scaled QP and the expansion, into :attr:`outputs` (through :attr:`_views`)."""
        n, ns, nq, nl, nx = self._dims
        kq, o, v, sol = self._kq, self.outputs, self._views, self._sol
        h_c, a_c = full[:, :kq], rows[:, :kq]
        norms = np.maximum(np.abs(h_c).max(0), np.abs(a_c).max(0, initial=0.0))
        d = o["d"]  # norm^(-1/2) where the norm is positive, else 1 (so r below)
        d[:] = 1.0
        np.power(norms, -0.5, out=d, where=norms > 0)
        a_d = np.multiply(a_c, d, out=v["a"])
        rn = np.abs(a_d).max(1, initial=0.0)
        r = np.ones(len(rn))
        np.divide(1.0, rn, out=r, where=rn > 0)
        np.multiply(h_c + h_c.T, np.outer(0.5 * d, d), out=v["h"])  # symmetric: made exact
        np.multiply(full[:, -1], d, out=o["g"])
        a_d *= r[:, None]
        np.multiply(r, self._lo - rows[:, -1], out=o["lba"])
        np.multiply(r, self._hi - rows[:, -1], out=o["uba"])
        wq = w[self._free]
        np.divide(self._lbq - wq, d, out=o["lbx"])
        np.divide(self._ubq - wq, d, out=o["ubx"])
        m_s = self._y[:, :ns, :]
        np.multiply(m_s[:, :, :kq], d, out=v["zs"])
        o["z0s"].reshape(n + 1, ns)[:] = m_s[:, :, -1]
        np.negative(sol[:, :, -1], out=o["al"].reshape(n, nl))
        np.negative(sol[:, :, :ns], out=v["ls"])
        np.multiply(sol[:, :, ns:ns + nq], -d.reshape(n, 1, nq), out=v["lq"])
        np.multiply(full[:, kq:kq + nx], d[:, None], out=v["gx"])
        np.multiply(rows[:, kq:kq + nx], r[:, None], out=v["ax"])
        v["z0x"][:] = m_s[:, :, kq:kq + nx]
