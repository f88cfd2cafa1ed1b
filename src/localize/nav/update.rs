//! The Kalman update: innovations and their covariance, and the fusion of one or several rows
//! with the optimal or a Schmidt gain, written out so that `P` stays exactly symmetric.

use nalgebra::{DMatrix, DVector};

use super::NavFilter;
#[cfg(doc)]
use super::NavParams;

/// Most rows of an update whose products are written out ([`NavFilter::innovation`]); nalgebra
/// hands products with all four dimensions above 5 to matrixmultiply, whose sums differ.
const SMALL_ROWS: usize = 5;

/// An innovation: measurement minus prediction, with its covariance and what is needed to fuse it.
#[derive(Debug, Clone, PartialEq)]
pub struct Innovation {
    /// `z - h(x)`.
    pub nu: DVector<f64>,
    /// `H P H^T + R`. The fusion and [`Innovation::whitened`] use its Cholesky factor as it
    /// was computed with the innovation, not this field.
    pub s: DMatrix<f64>,
    /// Normalised innovation squared `nu^T S^-1 nu` (chi-square with `nu.len()` dof under H0).
    pub nis: f64,
    pub(super) h: DMatrix<f64>,
    pub(super) r: DMatrix<f64>,
    /// The Cholesky factor of `s` in its lower triangle (the strict upper one is garbage), or
    /// `None` when `s` is not positive definite: factored once, for the NIS, the fusion and
    /// the whitening.
    pub(super) l: Option<DMatrix<f64>>,
    /// `H P` at the state it was computed from (`m x n`): the transpose of the `P H^T` the gain
    /// needs, to the bit, since `P` is kept exactly symmetric (see [`NavFilter::symmetrise`]).
    pub(super) hp: DMatrix<f64>,
}

/// A scalar innovation (one measurement row): `z - h(x)`, `H P H^T + R` and `nu^2 / s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarInnovation {
    /// `z - h(x)`.
    pub nu: f64,
    /// `H P H^T + R`.
    pub s: f64,
    /// Normalised innovation squared (chi-square with 1 dof under H0; infinite when `s` is not
    /// positive).
    pub nis: f64,
}

impl Innovation {
    /// The innovation whitened by the Cholesky factor of `S` (standard normal under H0), or `None`
    /// when `S` is not positive definite.
    pub fn whitened(&self) -> Option<DVector<f64>> {
        // Only the lower triangle is read (as of the zeroed factor `Cholesky::l` it replaces).
        self.l.as_ref()?.solve_lower_triangular(&self.nu)
    }
}

/// Writes `P <- entry(P)` over the column-major `n x n` slice `ps` of a symmetric `P`, each
/// off-diagonal pair set to the mean of its two updated entries (so `P` stays exactly
/// symmetric); with `all` false only the rows and columns of `corrected` states.
///
/// `mixed(p, c, o)` is the entry of a pair of a corrected state `c` and another `o`: with a
/// Schmidt gain (`K`'s row `o` zero) both of its entries reduce to the same `p - K_c (H P)_o`
/// (the other terms are exact zeros), so it is evaluated once and written to both.
pub(super) fn update_symmetric(
    ps: &mut [f64],
    n: usize,
    all: bool,
    corrected: &[bool],
    cs: &mut Vec<usize>,
    entry: impl Fn(f64, usize, usize) -> f64,
    mixed: impl Fn(f64, usize, usize) -> f64,
) {
    let pair = |ps: &mut [f64], i: usize, j: usize| {
        let (ij, ji) = (j * n + i, i * n + j);
        let mean = 0.5 * (entry(ps[ij], i, j) + entry(ps[ji], j, i));
        ps[ij] = mean;
        ps[ji] = mean;
    };
    // With `all` false, only the pairs with a corrected state: all of a corrected column, the
    // corrected rows of the others (each entry depends on its own old value only, so the order
    // of the pairs does not change a bit).
    cs.clear();
    if !all {
        cs.extend((0..n).filter(|&i| corrected[i]));
    }
    let one = |ps: &mut [f64], c: usize, o: usize| {
        let (co, oc) = (o * n + c, c * n + o);
        let v = mixed(ps[co], c, o);
        ps[co] = v;
        ps[oc] = v;
    };
    for j in 0..n {
        if all {
            for i in 0..j {
                pair(ps, i, j);
            }
        } else if corrected[j] {
            for i in 0..j {
                if corrected[i] {
                    pair(ps, i, j);
                } else {
                    one(ps, j, i);
                }
            }
        } else {
            for &i in cs.iter().take_while(|&&i| i < j) {
                one(ps, i, j);
            }
            continue;
        }
        let jj = j * n + j;
        ps[jj] = entry(ps[jj], j, j);
    }
}

impl NavFilter {
    /// The innovation of the rows `h` (`m x n`) with noise `r`. Up to [`SMALL_ROWS`] rows the
    /// products `H P` and `(H P) H^T` run over the non-zero columns of `h` only: for these shapes
    /// nalgebra's dense products are plain loops (it calls matrixmultiply only when all four
    /// dimensions exceed 5) that add the same terms in the same order plus exact zeros, so the
    /// result is the same to the bit. Beyond, the dense products.
    /// The covariance is first propagated to now ([`NavParams::cov_interval_s`]).
    pub(super) fn innovation(
        &mut self,
        h: DMatrix<f64>,
        nu: DVector<f64>,
        r: DMatrix<f64>,
    ) -> Innovation {
        self.propagate_cov();
        let (m, n) = h.shape();
        let (hp, s) = if m <= SMALL_ROWS {
            let mut hp = DMatrix::zeros(m, n);
            let mut s = DMatrix::zeros(m, m);
            let ps = self.p.as_slice();
            let hs = h.as_slice();
            // Only the non-zero entries of `h`: each sum starts at +0 and never holds -0, so
            // an exact zero term left out changes no bit. Row `a` of `H P` gains `h_ak P[k, :]`,
            // read as the contiguous column `k` (`P` is exactly symmetric).
            // The rows of `H P` are built contiguous (row-major), then stored column-major.
            let mut rows = std::mem::take(&mut self.scratch.hp);
            rows.clear();
            rows.resize(m * n, 0.0);
            for (k, hk) in hs.chunks_exact(m).enumerate() {
                let pk = &ps[k * n..(k + 1) * n];
                for (row, &v) in rows.chunks_exact_mut(n).zip(hk) {
                    if v == 0.0 {
                        continue;
                    }
                    for (x, &pkj) in row.iter_mut().zip(pk) {
                        *x += v * pkj;
                    }
                }
            }
            let hps = hp.as_mut_slice();
            for (a, row) in rows.chunks_exact(n).enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    hps[j * m + a] = x;
                }
            }
            self.scratch.hp = rows;
            for (k, hk) in hs.chunks_exact(m).enumerate() {
                let hpk = &hps[k * m..(k + 1) * m];
                for (b, &v) in hk.iter().enumerate() {
                    if v == 0.0 {
                        continue;
                    }
                    for a in 0..m {
                        s[(a, b)] += hpk[a] * v;
                    }
                }
            }
            s += &r;
            (hp, s)
        } else {
            let hp = &h * &self.p;
            let s = &hp * h.transpose() + &r;
            (hp, s)
        };
        let chol = s.clone().cholesky();
        let nis = chol
            .as_ref()
            .map(|c| nu.dot(&c.solve(&nu)))
            .unwrap_or(f64::INFINITY);
        Innovation {
            nu,
            s,
            nis,
            h,
            r,
            hp,
            l: chol.map(|c| c.unpack_dirty()),
        }
    }

    /// `H P` of one sparse row `h` ((state, value), in increasing state order, no repeats) into
    /// the scratch, and returns `H P H^T`: the sums of [`NavFilter::innovation`], in its order.
    pub(super) fn scalar_hp(&mut self, h: &[(usize, f64)]) -> f64 {
        self.propagate_cov();
        let n = self.x.len();
        let hp = &mut self.scratch.hp;
        hp.clear();
        hp.resize(n, 0.0);
        let ps = self.p.as_slice();
        for &(k, hk) in h {
            // P[k, :] as the contiguous column k (P is exactly symmetric).
            for (v, p) in hp.iter_mut().zip(&ps[k * n..(k + 1) * n]) {
                *v += hk * p;
            }
        }
        let mut hph = 0.0;
        for &(k, hk) in h {
            hph += hp[k] * hk;
        }
        hph
    }

    /// One scalar measurement `nu = z - h(x)` with the sparse row `h` (as
    /// [`NavFilter::scalar_hp`]) and noise variance `r_var`, fused when `accept` takes its
    /// innovation (and `s > 0`), correcting only `rows` when given (a Schmidt update): the
    /// arithmetic of [`NavFilter::innovation`] and [`NavFilter::fuse_rows`] for `m = 1` (the
    /// Schmidt one term for term, touching only the covariance entries its gain changes; the
    /// optimal one as the rank-one downdate `P - (H P)^T (H P) / s`), without allocating.
    /// Returns the innovation and whether `accept` took it.
    pub(super) fn fuse_scalar(
        &mut self,
        h: &[(usize, f64)],
        nu: f64,
        r_var: f64,
        rows: Option<&[usize]>,
        accept: impl FnOnce(&ScalarInnovation) -> bool,
    ) -> (ScalarInnovation, bool) {
        let h0 = self.baro_prediction_m();
        let out = self.fuse_scalar_unkept(h, nu, r_var, rows, accept);
        self.rebase_kept_baro(h0);
        out
    }

    /// [`NavFilter::fuse_scalar`] but for the kept baro innovations.
    fn fuse_scalar_unkept(
        &mut self,
        h: &[(usize, f64)],
        nu: f64,
        r_var: f64,
        rows: Option<&[usize]>,
        accept: impl FnOnce(&ScalarInnovation) -> bool,
    ) -> (ScalarInnovation, bool) {
        let s = self.scalar_hp(h) + r_var;
        // The Cholesky factor of [s] (nalgebra's: none unless s > 0), and nu S^-1 nu as its
        // two triangular solves.
        let l = (s > 0.0).then(|| s.sqrt());
        let nis = l.map_or(f64::INFINITY, |l| nu * ((nu / l) / l));
        let innov = ScalarInnovation { nu, s, nis };
        if !accept(&innov) {
            return (innov, false);
        }
        let Some(l) = l else {
            return (innov, true);
        };
        let n = self.x.len();
        if rows.is_none() {
            // The optimal gain: P - (H P)^T (H P) / s, as [`NavFilter::fuse_rows_optimal`].
            let sc = &mut *self.scratch;
            let w = &mut sc.k;
            w.clear();
            w.extend(sc.hp.iter().map(|v| v / l));
            let z = nu / l;
            for i in 0..n {
                self.x[i] += w[i] * z;
            }
            // Whole columns, contiguous: entries (i, j) and (j, i) are the same product taken
            // from the same (symmetric) entry, so P stays exactly symmetric.
            let ps = self.p.as_mut_slice();
            for (col, &wj) in ps.chunks_exact_mut(n).zip(w.iter()) {
                for (p, wi) in col.iter_mut().zip(w.iter()) {
                    *p -= wi * wj;
                }
            }
            self.fold_attitude();
            return (innov, true);
        }
        let sc = &mut *self.scratch;
        let corrected = &mut sc.corrected;
        corrected.clear();
        match rows {
            Some(rows) => {
                corrected.resize(n, false);
                for &i in rows {
                    if i < n {
                        corrected[i] = true;
                    }
                }
            }
            None => corrected.resize(n, true),
        }
        let hp = &sc.hp;
        let k = &mut sc.k;
        k.clear();
        k.extend((0..n).map(|i| if corrected[i] { (hp[i] / l) / l } else { 0.0 }));
        for i in 0..n {
            self.x[i] += k[i] * nu;
        }
        // Joseph form, expanded (as fuse_rows): P - K (H P) - (H P)^T K^T + K S K^T, then
        // symmetrised; both triangles' entries are computed in one pass and their mean written
        // to both, as symmetrise would. With a Schmidt gain only the rows and columns of the
        // corrected states change (elsewhere every term is an exact zero).
        let ps = self.p.as_mut_slice();
        let all = rows.is_none();
        let entry =
            |p: f64, i: usize, j: usize| ((p - k[i] * hp[j]) - k[j] * hp[i]) + (k[i] * s) * k[j];
        let mixed = |p: f64, c: usize, o: usize| p - k[c] * hp[o];
        let cs = &mut sc.corrected_idx;
        update_symmetric(ps, n, all, corrected, cs, entry, mixed);
        self.fold_attitude();
        (innov, true)
    }

    /// Fuses an innovation computed from this state, with the optimal gain (`P - W^T W`, the
    /// Joseph form's algebra for that gain: exactly symmetric, but it is the innovation's
    /// `H P` that keeps `P` positive, so the state must not have moved since). It uses the
    /// Cholesky factor of `S` taken with the innovation: an `innov.s` edited since is not read.
    pub fn fuse(&mut self, innov: &Innovation) {
        self.fuse_rows(innov, None);
        self.fuse_due();
    }

    /// [`NavFilter::fuse`], correcting only the states in `rows` when given (a Schmidt, or
    /// "consider", update: the other states keep their estimate, and the Joseph form keeps the
    /// covariance right for that suboptimal gain).
    ///
    /// Up to [`SMALL_ROWS`] rows the products are written out (nalgebra's for these shapes are
    /// plain loops: the same terms in the same order), `P H^T` is taken from the innovation's
    /// `H P` (its transpose to the bit: `P` is exactly symmetric) instead of computed again, and
    /// a Schmidt gain updates only the rows and columns of the states it corrects.
    pub(super) fn fuse_rows(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let h0 = self.baro_prediction_m();
        self.fuse_rows_unkept(innov, rows);
        self.rebase_kept_baro(h0);
    }

    /// [`NavFilter::fuse_rows`] but for the kept baro innovations.
    fn fuse_rows_unkept(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let m = innov.nu.len();
        if m > SMALL_ROWS {
            self.fuse_rows_dense(innov, rows);
            return;
        }
        let Some(l) = innov.l.as_ref() else {
            return;
        };
        if rows.is_none() {
            self.fuse_rows_optimal(innov, l);
            return;
        }
        let n = self.x.len();
        // K^T = S^-1 (H P), i.e. K = P H^T S^-1 (the two triangular solves of
        // `Cholesky::solve_mut`).
        // In the scratch's buffers (a Schmidt update per drag window and RSS epoch).
        let mut kt = std::mem::take(&mut self.scratch.kt);
        let mut corrected = std::mem::take(&mut self.scratch.corrected);
        let mut ks = std::mem::take(&mut self.scratch.ks);
        let mut khp = std::mem::take(&mut self.scratch.khp);
        kt.clear();
        kt.extend_from_slice(innov.hp.as_slice());
        {
            let mut kt = nalgebra::DMatrixViewMut::from_slice(&mut kt, m, n);
            l.solve_lower_triangular_unchecked_mut(&mut kt);
            l.ad_solve_lower_triangular_unchecked_mut(&mut kt);
        }
        corrected.clear();
        corrected.resize(n, true);
        if let Some(rows) = rows {
            for (i, c) in corrected.iter_mut().enumerate() {
                if !rows.contains(&i) {
                    *c = false;
                    kt[i * m..(i + 1) * m].fill(0.0);
                }
            }
        }
        let kts = kt.as_slice();
        let hp = innov.hp.as_slice();
        let s = &innov.s;
        let nu = &innov.nu;
        // Row i of K times the column j of an m-row matrix `v` (column-major), summed as
        // nalgebra's gemv: the first term, then the others in order.
        let dot = |i: usize, v: &[f64], j: usize| {
            let (ki, vj) = (&kts[i * m..(i + 1) * m], &v[j * m..(j + 1) * m]);
            let mut acc = ki[0] * vj[0];
            for a in 1..m {
                acc += ki[a] * vj[a];
            }
            acc
        };
        for i in 0..n {
            let dx = dot(i, nu.as_slice(), 0);
            self.x[i] += dx;
        }
        // Joseph form, expanded: (I - K H) P (I - K H)^T + K R K^T
        // = P - K (H P) - (H P)^T K^T + K S K^T, valid for any gain (the Schmidt one too), in
        // O(n^2 m) for m rows instead of O(n^3); then symmetrised, both triangles in one pass.
        // K S (n x m, row-major), K (H P) (n x n, column-major).
        ks.clear();
        ks.resize(n * m, 0.0);
        for i in 0..n {
            for b in 0..m {
                ks[i * m + b] = dot(i, s.as_slice(), b);
            }
        }
        khp.clear();
        khp.resize(n * n, 0.0);
        for j in 0..n {
            for i in 0..n {
                if corrected[i] {
                    khp[j * n + i] = dot(i, hp, j);
                }
            }
        }
        let all = rows.is_none();
        let ps = self.p.as_mut_slice();
        let entry = |p: f64, i: usize, j: usize| {
            let mut v = (p - khp[j * n + i]) - khp[i * n + j];
            for a in 0..m {
                v += ks[i * m + a] * kts[j * m + a];
            }
            v
        };
        let mixed = |p: f64, c: usize, o: usize| p - khp[o * n + c];
        let cs = &mut self.scratch.corrected_idx;
        update_symmetric(ps, n, all, &corrected, cs, entry, mixed);
        self.scratch.kt = kt;
        self.scratch.corrected = corrected;
        self.scratch.ks = ks;
        self.scratch.khp = khp;
        self.fold_attitude();
    }

    /// [`NavFilter::fuse_rows`] with the optimal gain `K = P H^T S^-1`, for which the Joseph
    /// form is `P - K S K^T = P - W^T W` with `W = L^-1 (H P)` (`S = L L^T`, `l` holding `L` in
    /// its lower triangle): a rank-`m` downdate in `n^2 m` products, both triangles as
    /// contiguous column axpys (the Joseph form's expansion costs about twice that), exactly
    /// symmetric by construction (entry `(i, j)` and `(j, i)` are the same products), and
    /// `x += W^T (L^-1 nu)`.
    fn fuse_rows_optimal(&mut self, innov: &Innovation, l: &DMatrix<f64>) {
        let m = innov.nu.len();
        let n = self.x.len();
        // Forward substitution, column by column of the m x n `H P` (column-major) and of nu.
        let forward = |v: &mut [f64]| {
            for a in 0..m {
                let mut acc = v[a];
                for b in 0..a {
                    acc -= l[(a, b)] * v[b];
                }
                v[a] = acc / l[(a, a)];
            }
        };
        // W and L^-1 nu in the scratch's buffers.
        let mut w = std::mem::take(&mut self.scratch.w);
        w.clear();
        w.extend_from_slice(innov.hp.as_slice());
        for col in w.chunks_exact_mut(m) {
            forward(col);
        }
        let mut z = std::mem::take(&mut self.scratch.z);
        z.clear();
        z.extend_from_slice(innov.nu.as_slice());
        forward(&mut z);
        let ws = w.as_slice();
        for i in 0..n {
            let wi = &ws[i * m..(i + 1) * m];
            let mut dx = 0.0;
            for a in 0..m {
                dx += wi[a] * z[a];
            }
            self.x[i] += dx;
        }
        // Row a of W over the states, contiguous; then column by column of P, one axpy per row:
        // P[i, j] - W[0, i] W[0, j] - W[1, i] W[1, j] - ..., the same products in the same order
        // for (j, i), so P stays exactly symmetric.
        let mut wt = std::mem::take(&mut self.scratch.k);
        wt.clear();
        wt.resize(m * n, 0.0);
        for (i, wi) in ws.chunks_exact(m).enumerate() {
            for (a, &v) in wi.iter().enumerate() {
                wt[a * n + i] = v;
            }
        }
        let ps = self.p.as_mut_slice();
        for (j, col) in ps.chunks_exact_mut(n).enumerate() {
            for row in wt.chunks_exact(n) {
                let wj = row[j];
                for (p, wi) in col.iter_mut().zip(row) {
                    *p -= wi * wj;
                }
            }
        }
        self.scratch.k = wt;
        self.scratch.w = w;
        self.scratch.z = z;
        self.fold_attitude();
    }

    /// [`NavFilter::fuse_rows`] with nalgebra's dense products (more than [`SMALL_ROWS`] rows).
    pub(super) fn fuse_rows_dense(&mut self, innov: &Innovation, rows: Option<&[usize]>) {
        let Some(chol) = innov.l.clone().map(nalgebra::Cholesky::pack_dirty) else {
            return;
        };
        // K = P H^T S^-1.
        let pht = &self.p * innov.h.transpose();
        let mut k = chol.solve(&pht.transpose()).transpose();
        if let Some(rows) = rows {
            for i in 0..k.nrows() {
                if !rows.contains(&i) {
                    k.row_mut(i).fill(0.0);
                }
            }
        }
        self.x += &k * &innov.nu;
        let hp = pht.transpose();
        let khp = &k * &hp;
        let ks = &k * &innov.s;
        self.p -= &khp;
        self.p -= khp.transpose();
        self.p.gemm(1.0, &ks, &k.transpose(), 1.0);
        self.symmetrise();
        self.fold_attitude();
    }
}
