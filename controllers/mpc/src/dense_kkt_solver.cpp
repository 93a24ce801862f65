#include "aero2/controllers/dense_kkt_solver.hpp"

#include <HSLLoader.h>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <mutex>

// LAPACK (Debian's liblapack3): Bunch–Kaufman LDLᵀ of a symmetric matrix and the solve with its factors.
// Fortran calling convention of gfortran: every argument by reference, the length of a CHARACTER argument
// appended as a hidden size_t.
extern "C" {
void dsytrf_(const char* uplo, const int* n, double* a, const int* lda, int* ipiv, double* work,
             const int* lwork, int* info, std::size_t uplo_len);
void dsytrs_(const char* uplo, const int* n, const int* nrhs, const double* a, const int* lda,
             const int* ipiv, double* b, const int* ldb, int* info, std::size_t uplo_len);
}

namespace aero2::ctl {

namespace {

// Workspace layout (our own; Ipopt treats A and IW as opaque between the calls):
//   A[0, nz)             the matrix values Ipopt wrote (kept intact: Ipopt may call ma27bd again on them)
//   A[nz, la − n²)       dsytrf's workspace (at least n, at most kBlock·n doubles)
//   A[la − n², la)       the dense factor, column-major, lower triangle (ma27cd finds it from LA and N)
//   IW[0, n)             dsytrf's pivot indices
constexpr int kBlock = 64;  // LAPACK's blocked dsytrf runs best with a workspace of n·NB (NB ≈ 32–64)

// INFO indices (0-based) of MA27's documented INFO array that Ipopt reads.
constexpr int kFlag = 0;    // IFLAG: 0 ok, 1 index out of range (ma27ad), 3 rank deficient, −3/−4 space
constexpr int kError = 1;   // IERROR: the rank (IFLAG 3) or the space needed (IFLAG −3/−4)
constexpr int kNrlnec = 4;  // recommended LA
constexpr int kNirnec = 5;  // recommended LIW
constexpr int kNegative = 14;  // number of negative eigenvalues
constexpr int kInfoSize = 20;

long long required_la(long long n, long long nz) {
  return nz + n * n + kBlock * n;
}

void clear_info(int* info) {
  std::fill(info, info + kInfoSize, 0);
}

}  // namespace

namespace dense_kkt {

void ma27id(int* icntl, double* cntl) {
  std::fill(icntl, icntl + 30, 0);
  std::fill(cntl, cntl + 5, 0.0);
  cntl[0] = 0.1;  // MA27's default pivot tolerance; Bunch–Kaufman's own threshold (α = (1 + √17)/8) is used
}

void ma27ad(int* n, int* nz, const int* irn, const int* icn, int* /*iw*/, int* /*liw*/, int* ikeep,
            int* /*iw1*/, int* nsteps, int* iflag, int* /*icntl*/, double* /*cntl*/, int* info, double* ops) {
  clear_info(info);
  const int dim = *n;
  bool out_of_range = false;
  for (int k = 0; k < *nz; ++k) {
    if (irn[k] < 1 || irn[k] > dim || icn[k] < 1 || icn[k] > dim) out_of_range = true;
  }
  const long long la = required_la(dim, *nz);
  if (dim < 1 || *nz < 0 || la > std::numeric_limits<int>::max()) {
    info[kFlag] = -1;  // MA27: N out of range
    info[kError] = dim;
    *iflag = info[kFlag];
    return;
  }
  std::fill(ikeep, ikeep + 3 * dim, 0);  // no pivot order: the factorisation pivots by itself
  *nsteps = 1;
  // MA27 warns (IFLAG 1) about entries outside the matrix and then ignores them; Ipopt treats the warning as
  // a fatal error in its Jacobian or Hessian, which is what it is.
  info[kFlag] = out_of_range ? 1 : 0;
  info[kNrlnec] = static_cast<int>(la);
  info[kNirnec] = dim;
  *iflag = info[kFlag];
  *ops = static_cast<double>(dim) * dim * dim / 3.0;
}

void ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la, int* iw, int* liw,
            int* /*ikeep*/, int* /*nsteps*/, int* maxfrt, int* /*iw1*/, int* /*icntl*/, double* /*cntl*/,
            int* info) {
  clear_info(info);
  const int dim = *n;
  const long long need = required_la(dim, *nz);
  if (*liw < dim) {
    info[kFlag] = -3;
    info[kError] = dim;
    return;
  }
  if (*la < need) {
    info[kFlag] = -4;
    info[kError] = static_cast<int>(need);
    return;
  }
  const std::size_t nn = static_cast<std::size_t>(dim) * static_cast<std::size_t>(dim);
  double* factor = a + (*la - static_cast<long long>(nn));
  std::fill(factor, factor + nn, 0.0);
  bool finite = true;
  for (int k = 0; k < *nz; ++k) {
    int i = irn[k] - 1;
    int j = icn[k] - 1;
    if (i < 0 || i >= dim || j < 0 || j >= dim) continue;  // MA27 ignores entries outside the matrix
    if (i < j) std::swap(i, j);                            // either triangle; stored in the lower one
    factor[static_cast<std::size_t>(i) + static_cast<std::size_t>(j) * dim] += a[k];  // duplicates summed
    if (!std::isfinite(a[k])) finite = false;
  }
  *maxfrt = dim;
  if (!finite) {
    // A non-finite matrix cannot be factorised; "singular" lets Ipopt perturb it or give up cleanly.
    info[kFlag] = 3;
    info[kError] = 0;
    return;
  }
  const int lwork = static_cast<int>(
      std::min<long long>(kBlock * static_cast<long long>(dim), *la - static_cast<long long>(nn) - *nz));
  int lapack_info = 0;
  dsytrf_("L", &dim, factor, &dim, iw, a + *nz, &lwork, &lapack_info, 1);
  // Inertia and rank from D: a 1 × 1 block counts by its sign, a 2 × 2 block (ipiv < 0 on both rows) by its
  // determinant (negative: one eigenvalue of each sign; positive: both of the sign of its diagonal). Only an
  // exactly zero pivot makes the matrix singular, as in MA27 with its default CNTL(3) = 0: a threshold
  // relative to the largest entry would call the barrier's legitimately tiny pivots zero (Σ ranges over many
  // orders of magnitude near the bounds) and send Ipopt into needless regularisation.
  int negative = 0;
  int rank = 0;
  for (int k = 0; k < dim; ++k) {
    const double d11 = factor[static_cast<std::size_t>(k) * (dim + 1)];
    if (iw[k] > 0 || k + 1 == dim) {
      if (d11 != 0.0) {
        ++rank;
        if (d11 < 0.0) ++negative;
      }
      continue;
    }
    const double d21 = factor[static_cast<std::size_t>(k) * (dim + 1) + 1];
    const double d22 = factor[static_cast<std::size_t>(k + 1) * (dim + 1)];
    const double det = d11 * d22 - d21 * d21;
    if (det < 0.0) {
      rank += 2;
      ++negative;
    } else if (det > 0.0) {
      rank += 2;
      if (d11 + d22 < 0.0) negative += 2;
    } else if (d11 != 0.0 || d22 != 0.0 || d21 != 0.0) {
      ++rank;
      if (d11 + d22 < 0.0) ++negative;
    }
    ++k;  // the block's second row
  }
  info[kNegative] = negative;
  if (lapack_info != 0 || rank < dim) {
    info[kFlag] = 3;
    info[kError] = rank;
  }
}

void ma27cd(int* n, double* a, int* la, int* iw, int* /*liw*/, double* /*w*/, int* /*maxfrt*/, double* rhs,
            int* /*iw1*/, int* /*nsteps*/, int* /*icntl*/, double* /*cntl*/) {
  const int dim = *n;
  const long long nn = static_cast<long long>(dim) * dim;
  const double* factor = a + (*la - nn);
  const int one = 1;
  int lapack_info = 0;
  dsytrs_("L", &dim, &one, factor, &dim, iw, rhs, &dim, &lapack_info, 1);
}

}  // namespace dense_kkt

void register_dense_kkt_solver() {
  static std::once_flag once;
  std::call_once(once, [] {
    LSL_setMA27(&dense_kkt::ma27ad, &dense_kkt::ma27bd, &dense_kkt::ma27cd, &dense_kkt::ma27id);
  });
}

}  // namespace aero2::ctl
