// A dense symmetric-indefinite linear solver for Ipopt's KKT systems, plugged in through MA27's calling
// sequence.
//
// Why: the condensed MPC's KKT matrix is a dense 60 × 60 block (the Hessian of the cost plus the barrier
// diagonal) and a warm-started solve takes 1–2 interior-point iterations. With MUMPS, Ipopt's only
// open-source sparse solver, most of a solve's time went into MUMPS's fixed per-call work (a symbolic
// analysis on every ReOptimizeTNLP, its memory bookkeeping and Fortran string handling, docs/mpc.md §3), not
// into arithmetic: a 60 × 60 Bunch–Kaufman factorisation is ≈ 72 k flops, a few µs.
//
// How: Ipopt 3.11's linear-solver loader (HSLLoader.h, installed with coinor-libipopt-dev) lets a program
// hand it the four MA27 entry points with LSL_setMA27(); `linear_solver ma27` then calls them in place of a
// loaded HSL library. These functions implement that documented interface (HSL MA27: ma27id sets defaults,
// ma27ad analyses a pattern and returns the workspace sizes, ma27bd factorises, ma27cd solves) with LAPACK's
// dense Bunch–Kaufman LDLᵀ (dsytrf/dsytrs): the matrix is assembled from Ipopt's triplets (duplicates summed,
// either triangle accepted, out-of-range entries ignored as MA27 does), factorised in the workspace Ipopt
// provides, and the inertia Ipopt needs is read from D (Sylvester's law: a 1 × 1 block's sign, a 2 × 2
// block's determinant). A zero pivot is reported as MA27's "rank deficient" so that Ipopt perturbs the
// system. It is not HSL code and not MA27's multifrontal method — only its interface.
//
// Dense means O(n³): meant for KKT systems of up to a few hundred rows (the condensed MPC: n = 60).
// MpcSolver chooses it for the condensed formulation (`controllers.mpc.solver.linear_solver: auto`).
// Reentrant (no global state): every call works only in the arrays it is given. Not real-time safe (it is
// called from inside Ipopt, which allocates).
#pragma once

namespace aero2::ctl {

// Registers the dense solver with Ipopt's loader as its MA27 (idempotent, thread-safe). After this call,
// Ipopt's `linear_solver ma27` uses it.
void register_dense_kkt_solver();

// The MA27 entry points (Fortran-style arguments: every scalar by pointer, 1-based indices in IRN/ICN).
// Declared for the tests, which check them against a direct solve. Only the arguments Ipopt uses are read.
namespace dense_kkt {
void ma27id(int* icntl, double* cntl);
void ma27ad(int* n, int* nz, const int* irn, const int* icn, int* iw, int* liw, int* ikeep, int* iw1,
            int* nsteps, int* iflag, int* icntl, double* cntl, int* info, double* ops);
void ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a, int* la, int* iw, int* liw,
            int* ikeep, int* nsteps, int* maxfrt, int* iw1, int* icntl, double* cntl, int* info);
void ma27cd(int* n, double* a, int* la, int* iw, int* liw, double* w, int* maxfrt, double* rhs, int* iw1,
            int* nsteps, int* icntl, double* cntl);
}  // namespace dense_kkt

}  // namespace aero2::ctl
