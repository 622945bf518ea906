/* The least-time solves of capaman_opt.timing, compiled (``timing.native`` loads them), each the
 * same steps as its NumPy (and CasADi) form, which machines without a C compiler run:
 *
 * - ``stage_rows``: the half-planes of every interval, ``reach._stages_uniform``;
 * - ``reach_pass``: the reachability pass of ``reach.reach`` (projections, backward sweep of the
 *   controllable sets, greedy forward sweep, the rows' residual);
 * - ``chain_least_time``: ``chain.least_time``, the rows near binding and the rounds that add broken
 *   ones around ``chain_ipm``, the Mehrotra predictor-corrector of ``chain._ipm``.
 *
 * Why C: an iteration is ~100 array operations on arrays of a few thousand entries, where NumPy's
 * per-call overhead is most of the time.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* f, grad, Hessian diagonal hd and off-diagonal ho of sum c / (sqrt x_i + sqrt x_i+1) */
static double objective(int n, const double *x, const double *c, const double *fixed, double *grad, double *hd,
                        double *ho, double *r, double *gn, double *hn)
{
    for (int k = 0; k <= n; k++) {
        if (fixed[k] != 0.0) {
            r[k] = 0.0;
            gn[k] = 0.0;
            hn[k] = 0.0;
        } else {
            r[k] = sqrt(x[k] > 1e-300 ? x[k] : 1e-300);
            gn[k] = 0.5 / r[k];
            hn[k] = -0.25 / (r[k] * x[k]);
        }
        grad[k] = 0.0;
        hd[k] = 0.0;
    }
    double f = 0.0;
    for (int i = 0; i < n; i++) {
        const double s = r[i] + r[i + 1];
        const double f1 = -c[i] / (s * s), f2 = 2.0 * c[i] / (s * s * s);
        const double g0 = gn[i], g1 = gn[i + 1];
        f += c[i] / s;
        grad[i] += f1 * g0;
        grad[i + 1] += f1 * g1;
        hd[i] += f2 * g0 * g0 + f1 * hn[i];
        hd[i + 1] += f2 * g1 * g1 + f1 * hn[i + 1];
        ho[i] = f2 * g0 * g1;
    }
    return f;
}

/* The tridiagonal matrix (diagonal d, off-diagonal e; SPD) factored once for the two solves of an
 * iteration (Thomas' forward sweep): inv[i] = 1 / pivot_i, cp[i] = e_i / pivot_i. */
static void factor(int n1, const double *d, const double *e, double *inv, double *cp)
{
    double c_prev = 0.0;
    for (int i = 0; i < n1; i++) {
        const double em = i > 0 ? e[i - 1] : 0.0;
        inv[i] = 1.0 / (d[i] - em * c_prev);
        cp[i] = (i < n1 - 1 ? e[i] : 0.0) * inv[i];
        c_prev = cp[i];
    }
}

/* x with (d, e) x = rhs, from ``factor``'s inv and cp (rr: work) */
static void solve(int n1, const double *e, const double *inv, const double *cp, const double *rhs, double *x,
                  double *rr)
{
    double r_prev = 0.0;
    for (int i = 0; i < n1; i++) {
        rr[i] = (rhs[i] - (i > 0 ? e[i - 1] : 0.0) * r_prev) * inv[i];
        r_prev = rr[i];
    }
    double nxt = 0.0;
    for (int i = n1 - 1; i >= 0; i--) {
        x[i] = rr[i] - cp[i] * nxt;
        nxt = x[i];
    }
}

/* The steps (dl, dz) from dx (rcz: the complementarity residual over z), and the largest steps to
 * the boundary of z and of lam (bz, bl; iz, il: 1 / z, 1 / lam) */
static void recover(int n, const int *at, const double *P, const double *Q, const double *dx, const double *d,
                    const double *rp, const double *rcz, const double *iz, const double *il, double *dl, double *dz,
                    double *bz, double *bl)
{
    double wz = 0.0, wl = 0.0;
    for (int i = 0; i < n; i++) {
        const double a = dx[i], b = dx[i + 1];
        for (int k = at[i]; k < at[i + 1]; k++) {
            const double t = P[k] * a + Q[k] * b;
            dl[k] = d[k] * (t + rp[k]) - rcz[k];
            dz[k] = -rp[k] - t;
            const double tz = -dz[k] * iz[k], tl = -dl[k] * il[k];
            if (tz > wz) wz = tz;
            if (tl > wl) wl = tl;
        }
    }
    *bz = wz > 0 ? 1.0 / wz : INFINITY;
    *bl = wl > 0 ? 1.0 / wl : INFINITY;
}

/* The corrector's right-hand side: rcz = (z lam + dza dla - target) / z (without dza dla when NULL)
 * and rhs = base + G^T rcz (0 at the fixed nodes) */
static void corrector(int n, const int *at, const double *P, const double *Q, const double *z, const double *lam,
                      const double *dza, const double *dla, double target, const double *iz, const double *fixed,
                      const double *base, double *rcz, double *rhs)
{
    double carry = 0.0;
    for (int i = 0; i < n; i++) {
        double sp = 0.0, sq = 0.0;
        for (int k = at[i]; k < at[i + 1]; k++) {
            rcz[k] = (z[k] * lam[k] + (dza ? dza[k] * dla[k] : 0.0) - target) * iz[k];
            sp += P[k] * rcz[k];
            sq += Q[k] * rcz[k];
        }
        rhs[i] = fixed[i] != 0.0 ? 0.0 : base[i] + carry + sp;
        carry = sq;
    }
    rhs[n] = fixed[n] != 0.0 ? 0.0 : base[n] + carry;
}

/* The step from `alpha`, halved until no product z lam falls below `central` of their mean: a pair
 * running to (0, 0) together (where the optimum is degenerate) would end the iteration in 0 / 0 */
static double centred(int m, const double *z, const double *lam, const double *dz, const double *dl, double alpha,
                      double central)
{
    for (int h = 0; h < 20; h++) {
        double lo = INFINITY, sum = 0.0;
        for (int k = 0; k < m; k++) {
            const double zl = (z[k] + alpha * dz[k]) * (lam[k] + alpha * dl[k]);
            sum += zl;
            if (zl < lo) lo = zl;
        }
        if (lo >= central * sum / m) break;
        alpha *= 0.5;
    }
    return alpha;
}

/* chain_ipm: the least-time b from a feasible profile,
 *
 *     min sum_i c_i / (sqrt x_i + sqrt x_i+1)   s.t.   P x_i + Q x_i+1 <= S  (rows of interval i).
 *
 * The rows are listed interval by interval: rows at[i] to at[i+1] - 1 are interval i's
 * (m = at[n] rows in all). fixed[k] != 0 holds node k at 0. x holds the start on entry (the
 * feasible profile, before it is shrunk into the interior and floored, as ``_ipm``'s ``start``)
 * and the result on exit. out = [f, gap / f, converged, iterations]. Returns 0, or -1 when
 * memory ran out.
 *
 * The loops over the rows are fused interval by interval (an iteration reads each row's data a
 * few times instead of ~15), and the tridiagonal matrix is factored once for its two solves.
 */
int chain_ipm(int n, const int *at, const double *P, const double *Q, const double *S, const double *c,
              const double *fixed, double *x, double floor_, double shrink, double mu0, double gap_tol,
              double central, double stall, int plain_after, int max_iter, double *out)
{
    const int n1 = n + 1, m = at[n];
    double *buf = malloc(sizeof(double) * (11 * (size_t)m + 14 * (size_t)n1));
    if (!buf) return -1;
    double *z = buf, *lam = z + m, *d = lam + m, *rp = d + m, *dza = rp + m, *dla = dza + m, *dz = dla + m,
           *dl = dz + m, *rcz = dl + m, *iz = rcz + m, *il = iz + m;
    double *grad = il + m, *hd = grad + n1, *ho = hd + n1, *diag = ho + n1, *off = diag + n1, *base = off + n1,
           *rhs = base + n1, *dx = rhs + n1, *cp = dx + n1, *rr = cp + n1, *r = rr + n1, *gn = r + n1,
           *hn = gn + n1, *inv = hn + n1;

    double scale = 1.0;
    for (int k = 0; k < n1; k++) {
        const double s = shrink * x[k];
        x[k] = fixed[k] != 0.0 ? 0.0 : (s > floor_ ? s : floor_);
        if (fabs(x[k]) > scale) scale = fabs(x[k]);
    }
    const double f0 = objective(n, x, c, fixed, grad, hd, ho, r, gn, hn);
    for (int i = 0; i < n; i++) {
        for (int k = at[i]; k < at[i + 1]; k++) {
            const double sl = S[k] - (P[k] * x[i] + Q[k] * x[i + 1]);
            z[k] = sl > 1e-6 * scale ? sl : 1e-6 * scale; /* rows the start breaks: driven to them */
            lam[k] = (mu0 * f0 / m) / z[k];
        }
    }

    int it = 0, converged = 0, since = 0; /* iterations since the gap last halved the least before it */
    double gap = INFINITY, f = NAN, best = INFINITY;
    for (it = 1; it <= max_iter; it++) {
        f = objective(n, x, c, fixed, grad, hd, ho, r, gn, hn);
        /* residuals, the gap, and the reduced Newton system (H + G^T D G) dx = -rd - G^T D rp + G^T (rc / z),
         * D = lam / z, in one pass over the rows */
        gap = 0.0;
        double rpmax = 0.0, carry_l = 0.0, carry_g = 0.0, carry_d = 0.0;
        for (int i = 0; i < n; i++) {
            const double a = x[i], b = x[i + 1];
            double sl_p = 0.0, sl_q = 0.0, sg_p = 0.0, sg_q = 0.0, dpp = 0.0, dqq = 0.0, dpq = 0.0;
            for (int k = at[i]; k < at[i + 1]; k++) {
                rp[k] = P[k] * a + Q[k] * b + z[k] - S[k];
                gap += z[k] * lam[k];
                if (fabs(rp[k]) > rpmax) rpmax = fabs(rp[k]);
                iz[k] = 1.0 / z[k];
                il[k] = 1.0 / lam[k];
                d[k] = lam[k] * iz[k];
                const double gd = d[k] * rp[k], dp = d[k] * P[k];
                sl_p += P[k] * lam[k];
                sl_q += Q[k] * lam[k];
                sg_p += P[k] * gd;
                sg_q += Q[k] * gd;
                dpp += dp * P[k];
                dqq += d[k] * Q[k] * Q[k];
                dpq += dp * Q[k];
            }
            /* node i is complete: G^T lam (in rhs, for the predictor too), G^T D rp (in base), diag */
            rhs[i] = carry_l + sl_p;
            base[i] = carry_g + sg_p;
            diag[i] = hd[i] + carry_d + dpp;
            carry_l = sl_q;
            carry_g = sg_q;
            carry_d = dqq;
            off[i] = (fixed[i] != 0.0 || fixed[i + 1] != 0.0) ? 0.0 : ho[i] + dpq;
        }
        rhs[n] = carry_l;
        base[n] = carry_g;
        diag[n] = hd[n] + carry_d;
        if (!isfinite(gap)) break;
        if (gap < 0.5 * best) {
            best = gap;
            since = 0;
        } else {
            since++;
        }
        if (gap <= gap_tol * f && rpmax <= 1e-10 * scale) {
            converged = 1;
            break;
        }
        for (int k = 0; k < n1; k++) {
            const double rd = fixed[k] != 0.0 ? 0.0 : grad[k] + rhs[k];
            base[k] = -rd - base[k];
            if (fixed[k] != 0.0) diag[k] = 1.0;
            /* predictor (affine scaling): rc = z lam, so G^T (rc / z) = G^T lam */
            rhs[k] = fixed[k] != 0.0 ? 0.0 : base[k] + rhs[k];
        }
        factor(n1, diag, off, inv, cp);
        const double mu = gap / m;
        solve(n1, off, inv, cp, rhs, dx, rr);
        double bz, bl;
        recover(n, at, P, Q, dx, d, rp, lam, iz, il, dla, dza, &bz, &bl);
        double a_aff = 1.0;
        if (bz < a_aff) a_aff = bz;
        if (bl < a_aff) a_aff = bl;
        double sa = 0.0;
        for (int k = 0; k < m; k++) sa += (z[k] + a_aff * dza[k]) * (lam[k] + a_aff * dla[k]);
        const double sg = sa / m / mu, sigma = sg * sg * sg;
        /* corrector, centred: rc = z lam + dza dla - sigma mu (Mehrotra's term dza dla only while the gap keeps
         * halving: on a nonlinear objective it can keep the iterates cycling) */
        const int second = since < plain_after;
        corrector(n, at, P, Q, z, lam, second ? dza : NULL, second ? dla : NULL, sigma * mu, iz, fixed, base, rcz,
                  rhs);
        solve(n1, off, inv, cp, rhs, dx, rr);
        recover(n, at, P, Q, dx, d, rp, rcz, iz, il, dl, dz, &bz, &bl);
        double a_max = 1.0, t = 0.995 * (bz < bl ? bz : bl);
        if (t < a_max) a_max = t;
        double alpha = centred(m, z, lam, dz, dl, a_max, central);
        if (alpha < stall * a_max) {
            /* the products left the centre: step back to it instead (sigma = 1, no second-order term) */
            corrector(n, at, P, Q, z, lam, NULL, NULL, mu, iz, fixed, base, rcz, rhs);
            solve(n1, off, inv, cp, rhs, dx, rr);
            recover(n, at, P, Q, dx, d, rp, rcz, iz, il, dl, dz, &bz, &bl);
            a_max = 1.0;
            t = 0.995 * (bz < bl ? bz : bl);
            if (t < a_max) a_max = t;
            alpha = centred(m, z, lam, dz, dl, a_max, central);
        }
        for (int k = 0; k < n1; k++) x[k] = fixed[k] != 0.0 ? 0.0 : x[k] + alpha * dx[k];
        for (int k = 0; k < m; k++) {
            z[k] += alpha * dz[k];
            lam[k] += alpha * dl[k];
        }
    }
    if (it > max_iter) it = max_iter;
    for (int k = 0; k < n1; k++) x[k] = fixed[k] != 0.0 ? 0.0 : (converged || x[k] > 0.0 ? x[k] : 0.0);
    out[0] = f;
    out[1] = gap / (converged ? f : (f > 1e-300 ? f : 1e-300));
    out[2] = converged;
    out[3] = it;
    free(buf);
    return 0;
}

/* chain_least_time: ``chain.least_time`` -- every row of the grid (``chain.all_rows``: interval i's
 * rows of the stages, P, Q, S (n, w), with the coefficients of fixed nodes dropped, then the bounds
 * 0 <= x_i <= ub_i of its first node, and of the last node on the last interval), the ones within
 * `near` of binding at `start` (and the rows x >= 0) into ``chain_ipm``; the rows its result breaks
 * are added and it runs again (three rounds at most). `big` marks the stages' padding.
 * x: the result; out = [f, gap / f, converged, iterations (summed)]. Returns 0, -1: out of memory.
 */
int chain_least_time(int n, int w, const double *P, const double *Q, const double *S, const double *ub,
                     const double *fixed, const double *c, const double *start, double near, double big,
                     double floor_, double shrink, double mu0, double gap_tol, double central, double stall,
                     int plain_after, int max_iter, double *x, double *out)
{
    const int wt = w + 4, n1 = n + 1;
    const size_t nw = (size_t)n * wt;
    double *rp = malloc(sizeof(double) * 6 * nw), *x0 = malloc(sizeof(double) * n1);
    char *real = malloc(2 * nw);
    int *at = malloc(sizeof(int) * (size_t)(n + 1));
    int status = -1;
    if (!rp || !x0 || !real || !at) goto done;
    double *rq = rp + nw, *rs = rq + nw, *cp = rs + nw, *cq = cp + nw, *cs = cq + nw;
    char *keep = real + nw;
    for (int k = 0; k < n1; k++) x0[k] = fixed[k] != 0.0 ? 0.0 : start[k];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < wt; j++) {
            const size_t e = (size_t)i * wt + j;
            double p = 0.0, q = 0.0, sv = 1.0;
            char m = 0;
            if (j < w) {
                const size_t e0 = (size_t)i * w + j;
                p = fixed[i] != 0.0 ? 0.0 : P[e0];
                q = fixed[i + 1] != 0.0 ? 0.0 : Q[e0];
                m = S[e0] < big / 2 && (p != 0.0 || q != 0.0);
                sv = S[e0];
            } else {
                const int b = j - w, node = b < 2 ? i : i + 1, last = i == n - 1;
                const int free_ = fixed[node] == 0.0, up = free_ && ub[node] < big / 2;
                if (b < 2 || last) {
                    const double coef = (b % 2 == 0) ? -1.0 : 1.0;
                    m = (b % 2 == 0) ? free_ : up;
                    if (b < 2)
                        p = coef;
                    else
                        q = coef;
                    sv = (b % 2 == 0) ? 0.0 : (up ? ub[node] : 0.0);
                }
            }
            if (!m) p = q = 0.0, sv = 1.0;
            rp[e] = p;
            rq[e] = q;
            rs[e] = sv;
            real[e] = m;
            const double size = x0[i] + x0[i + 1] + 1e-300, slack = sv - (p * x0[i] + q * x0[i + 1]);
            keep[e] = m && (slack <= near * size || sv == 0.0);
        }
    }
    int its = 0, converged = 0, broken = 0;
    for (int round = 0; round < 3; round++) {
        int mcount = 0;
        at[0] = 0;
        for (int i = 0; i < n; i++) {
            for (int j = 0; j < wt; j++) {
                const size_t e = (size_t)i * wt + j;
                if (!keep[e]) continue;
                cp[mcount] = rp[e];
                cq[mcount] = rq[e];
                cs[mcount] = rs[e];
                mcount++;
            }
            at[i + 1] = mcount;
        }
        for (int k = 0; k < n1; k++) x[k] = x0[k];
        if (chain_ipm(n, at, cp, cq, cs, c, fixed, x, floor_, shrink, mu0, gap_tol, central, stall, plain_after,
                      max_iter, out))
            goto done;
        its += (int)out[3];
        converged = out[2] != 0.0;
        broken = 0;
        for (int i = 0; i < n; i++) {
            const double size = x0[i] + x0[i + 1] + 1e-300;
            for (int j = 0; j < wt; j++) {
                const size_t e = (size_t)i * wt + j;
                if (!real[e] || keep[e]) continue;
                if (rp[e] * x[i] + rq[e] * x[i + 1] - rs[e] > 1e-12 * (size + fabs(rs[e]))) {
                    keep[e] = 1;
                    broken = 1;
                }
            }
        }
        if (!converged || !broken) break;
    }
    out[2] = converged && !broken;
    out[3] = its;
    status = 0;
done:
    free(rp);
    free(x0);
    free(real);
    free(at);
    return status;
}

/* ---------------------------------------------------------------- the reachability pass */

/* whether some b_i+1 meets interval i's rows in both b_i and b_i+1 at b_i = x */
static int meets(int w, const double *p, const double *q, const double *s, double x)
{
    double lo = -INFINITY, hi = INFINITY;
    for (int j = 0; j < w; j++) {
        if (p[j] == 0.0 || q[j] == 0.0) continue;
        const double y = (s[j] - p[j] * x) / q[j];
        if (q[j] > 0.0) {
            if (y < hi) hi = y;
        } else if (y > lo) {
            lo = y;
        }
    }
    return lo <= hi;
}

/* reach_pass: the controllable sets (lo, hi) of b at the n + 1 nodes and, when none is empty, the
 * greedy profile b (clipped to [lb, ub]) and the rows' largest relative excess at it (resid).
 *
 * Interval i's rows are P[i w + j] b_i + Q[i w + j] b_i+1 <= S[i w + j] (normalised; padding rows
 * have S = big). Returns -1 when the sets are all nonempty, else the last node where one is empty
 * (or where an interval's rows cannot all hold); -2 when memory ran out.
 */
int reach_pass(int n, int w, const double *P, const double *Q, const double *S, const double *lb,
               const double *ub, double zero, double empty_tol, double big, double *lo, double *hi, double *b,
               double *resid)
{
    double *buf = malloc(sizeof(double) * 4 * (size_t)n);
    char *bad = malloc((size_t)n + 1);
    if (!buf || !bad) {
        free(buf);
        free(bad);
        return -2;
    }
    double *lpre = buf, *hpre = lpre + n, *jlo = hpre + n, *jhi = jlo + n;
    /* what does not depend on K_i+1: the projection of interval i's polygon on b_i (Fourier-Motzkin
     * over pairs of rows bounding b_i+1 from above and below, where the single rows do not meet it at
     * both ends), and the bounds on b_i+1 from the rows in b_i+1 only */
    for (int i = 0; i < n; i++) {
        const double *p = P + (size_t)i * w, *q = Q + (size_t)i * w, *s = S + (size_t)i * w;
        double h = ub[i] < big ? ub[i] : big, l = lb[i] > -big ? lb[i] : -big, jh = big, jl = -big;
        bad[i] = 0;
        for (int j = 0; j < w; j++) {
            if (q[j] == 0.0 && p[j] != 0.0) {
                const double r = s[j] / p[j];
                if (p[j] > 0.0) {
                    if (r < h) h = r;
                } else if (r > l) {
                    l = r;
                }
            } else if (p[j] == 0.0 && q[j] != 0.0) {
                const double r = s[j] / q[j];
                if (q[j] > 0.0) {
                    if (r < jh) jh = r;
                } else if (r > jl) {
                    jl = r;
                }
            } else if (p[j] == 0.0 && q[j] == 0.0 && s[j] < -empty_tol * (1.0 + fabs(s[j]))) {
                bad[i] = 1;
            }
        }
        if (!(meets(w, p, q, s, h) && meets(w, p, q, s, l))) {
            double h2 = big, l2 = -big;
            for (int j1 = 0; j1 < w; j1++) {
                if (p[j1] == 0.0 || !(q[j1] > 0.0)) continue;
                for (int j2 = 0; j2 < w; j2++) {
                    if (p[j2] == 0.0 || !(q[j2] < 0.0)) continue;
                    /* (-q2) row1 + q1 row2 eliminates b_i+1: e b_i <= f */
                    const double e = q[j1] * p[j2] - q[j2] * p[j1], f = q[j1] * s[j2] - q[j2] * s[j1];
                    if (fabs(e) < zero) {
                        if (f < -empty_tol * (1.0 + fabs(f))) bad[i] = 1;
                    } else if (e > 0.0) {
                        if (f / e < h2) h2 = f / e;
                    } else if (f / e > l2) {
                        l2 = f / e;
                    }
                }
            }
            if (h2 < h) h = h2;
            if (l2 > l) l = l2;
        }
        hpre[i] = h;
        lpre[i] = l;
        jhi[i] = jh;
        jlo[i] = jl;
    }
    /* backward: K_i from K_i+1 (rows with both coefficients: a row with p > 0 bounds b_i from above,
     * loosest at the end of K_i+1 its sign of q picks; p < 0 from below) */
    lo[n] = lb[n];
    hi[n] = ub[n] < big ? ub[n] : big;
    for (int i = n - 1; i >= 0; i--) {
        const double *p = P + (size_t)i * w, *q = Q + (size_t)i * w, *s = S + (size_t)i * w;
        const double clo = lo[i + 1] > jlo[i] ? lo[i + 1] : jlo[i], chi = hi[i + 1] < jhi[i] ? hi[i + 1] : jhi[i];
        double h = hpre[i], l = lpre[i];
        for (int j = 0; j < w; j++) {
            if (p[j] == 0.0 || q[j] == 0.0) continue;
            const double a = s[j] / p[j], c = q[j] / p[j];
            const double v = a - (q[j] > 0.0 ? c : 0.0) * clo - (q[j] < 0.0 ? c : 0.0) * chi;
            if (p[j] > 0.0) {
                h = fmin(h, v);
            } else {
                l = fmax(l, v);
            }
        }
        lo[i] = l;
        hi[i] = h;
    }
    int empty = -1;
    for (int k = 0; k <= n; k++) {
        const double tol = empty_tol * (1.0 + fabs(hi[k]));
        int e = lo[k] > hi[k] + tol;
        if (k < n) {
            const double a = lo[k + 1] > jlo[k] ? lo[k + 1] : jlo[k], c = hi[k + 1] < jhi[k] ? hi[k + 1] : jhi[k];
            e = e || bad[k] || a > c + empty_tol * (1.0 + fabs(hi[k + 1]));
        }
        if (e) empty = k;
    }
    if (empty < 0) {
        /* forward: the largest b_i+1 in K_i+1 the rows allow from b_i (then clipped to the node bounds) */
        b[0] = hi[0];
        for (int i = 0; i < n; i++) {
            const double *p = P + (size_t)i * w, *q = Q + (size_t)i * w, *s = S + (size_t)i * w;
            double nb = hi[i + 1];
            for (int j = 0; j < w; j++)
                if (q[j] > 0.0) nb = fmin(nb, s[j] / q[j] - (p[j] / q[j]) * b[i]);
            b[i + 1] = nb;
        }
        for (int k = 0; k <= n; k++) b[k] = b[k] < lb[k] ? lb[k] : (b[k] > ub[k] ? ub[k] : b[k]);
        double worst = 0.0;
        for (int i = 0; i < n; i++) {
            const double *p = P + (size_t)i * w, *q = Q + (size_t)i * w, *s = S + (size_t)i * w;
            for (int j = 0; j < w; j++) {
                if (!(s[j] < big / 2)) continue;
                const double u = p[j] * b[i], v = q[j] * b[i + 1];
                const double r = (u + v - s[j]) / (fabs(s[j]) + fabs(u) + fabs(v) + 1e-300);
                if (r > worst) worst = r;
            }
        }
        *resid = worst;
    }
    free(buf);
    free(bad);
    return empty;
}

/* ---------------------------------------------------------------- the half-planes of the intervals */

/* stage_rows: ``reach.stages`` on a uniform layout. Family f has k[f] points on every interval,
 * interval by interval, each with 3 cranks: its rows value = u b_i + w b_i+1 + gamma in [lo_f, hi_f]
 * (U, W, G: the families' (n k_f, 3) arrays one after the other). Each finite bound is a half-plane
 * p b_i + q b_i+1 <= s, normalised to max(|p|, |q|) = 1 (coefficients below `zero` then 0); the
 * copies of one direction across a point's cranks (to `same`) are merged into the tightest. The
 * kept rows of interval i go to row i of P, Q, S (n rows of `width` columns, returned; padding
 * 0 b_i + 0 b_i+1 <= big). P, Q, S must hold n * (the sum of 6 k_f) entries; -1: out of memory.
 */
int stage_rows(int n, int nf, const int *k, const double *U, const double *W, const double *G, const double *lo,
               const double *hi, double zero, double same, double big, double *P, double *Q, double *S)
{
    int total = 0;
    for (int f = 0; f < nf; f++) total += 3 * k[f] * (isfinite(lo[f]) + isfinite(hi[f]));
    if (total == 0) {
        for (int i = 0; i < n; i++) {
            P[i] = 0.0;
            Q[i] = 0.0;
            S[i] = big;
        }
        return 1;
    }
    double *tp = malloc(sizeof(double) * 3 * (size_t)n * total);
    char *keep = malloc((size_t)n * total);
    if (!tp || !keep) {
        free(tp);
        free(keep);
        return -1;
    }
    double *tq = tp + (size_t)n * total, *ts = tq + (size_t)n * total;
    int col = 0;
    size_t base = 0; /* the family's first entry in U, W, G */
    for (int f = 0; f < nf; f++) {
        for (int side = 0; side < 2; side++) {
            const double sign = side == 0 ? 1.0 : -1.0, bound = side == 0 ? hi[f] : lo[f];
            if (!isfinite(bound)) continue;
            for (int i = 0; i < n; i++) {
                for (int t = 0; t < k[f]; t++) {
                    const size_t src = base + ((size_t)i * k[f] + t) * 3;
                    const size_t dst = (size_t)i * total + col + 3 * t;
                    double *p = tp + dst, *q = tq + dst, *s = ts + dst;
                    char *kp = keep + dst;
                    for (int c = 0; c < 3; c++) {
                        p[c] = sign * U[src + c];
                        q[c] = sign * W[src + c];
                        s[c] = sign * (bound - G[src + c]);
                        const double nrm = fabs(p[c]) > fabs(q[c]) ? fabs(p[c]) : fabs(q[c]);
                        if (nrm > 0) {
                            p[c] /= nrm;
                            q[c] /= nrm;
                            s[c] /= nrm;
                        }
                        if (fabs(p[c]) < zero) p[c] = 0.0;
                        if (fabs(q[c]) < zero) q[c] = 0.0;
                        kp[c] = 1;
                    }
                    for (int j = 1; j < 3; j++) {
                        for (int a = 0; a < j; a++) {
                            if (kp[a] && kp[j] && fabs(p[j] - p[a]) < same && fabs(q[j] - q[a]) < same) {
                                if (s[j] < s[a]) s[a] = s[j];
                                kp[j] = 0;
                            }
                        }
                    }
                }
            }
            col += 3 * k[f];
        }
        base += (size_t)n * k[f] * 3;
    }
    int width = 1;
    for (int i = 0; i < n; i++) {
        int cnt = 0;
        for (int j = 0; j < total; j++) cnt += keep[(size_t)i * total + j];
        if (cnt > width) width = cnt;
    }
    for (int i = 0; i < n; i++) {
        int out = 0;
        for (int j = 0; j < total; j++) {
            const size_t e = (size_t)i * total + j;
            if (!keep[e]) continue;
            P[(size_t)i * width + out] = tp[e];
            Q[(size_t)i * width + out] = tq[e];
            S[(size_t)i * width + out] = ts[e];
            out++;
        }
        for (; out < width; out++) {
            P[(size_t)i * width + out] = 0.0;
            Q[(size_t)i * width + out] = 0.0;
            S[(size_t)i * width + out] = big;
        }
    }
    free(tp);
    free(keep);
    return width;
}
