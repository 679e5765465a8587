/* Small dense linear algebra for the standalone controllers' setup, following the numpy and
 * scipy routines the Python laws call, so that their results agree to rounding: Gaussian
 * elimination with partial pivoting (LAPACK's dgesv), a one-sided Jacobi SVD (the singular
 * values and vectors numpy.linalg.pinv uses), numpy's pairwise sum, and scipy.linalg.expm's
 * algorithm (Al-Mohy and Higham's choice of the Pade degree and the squarings). */
#ifndef SMARTPLATE_DENSE_H
#define SMARTPLATE_DENSE_H

/* x = A^-1 b for the n x n a (row-major, destroyed), in b: 0, or -1 if singular. */
int dense_solve(int n, double *a, double *b);
/* The same for the n x cols right-hand sides b (row-major), in b. */
int dense_solve_many(int n, double *a, double *b, int cols);
/* out (rows x cols) = a (rows x inner) b (inner x cols); out (cols x rows) = a^T. */
void dense_matmul(int rows, int inner, int cols, const double *a, const double *b,
                  double *out);
void dense_transpose(int rows, int cols, const double *a, double *out);
/* The rows x cols a (rows >= cols, row-major, destroyed: it becomes U Sigma): the singular
 * values (descending) in s and V (cols x cols) in v. */
void dense_jacobi_svd(int rows, int cols, double *a, double *s, double *v);
/* numpy's sum of a vector of n <= 128 (pairwise from 8 on, as numpy rounds it). */
double dense_numpy_sum(const double *x, int n);
/* exp(a) of the n x n a (row-major) into out: scaling and squaring with the Pade approximant
 * of degree m and the number of squarings s chosen as Al-Mohy and Higham's algorithm chooses
 * them (SIAM J. Matrix Anal. Appl. 31(3), 2009: the eta_k from exact norms of powers, the
 * backward-error bound from the 1-norms of |A|'s powers), as scipy.linalg.expm does: 0, or
 * -1 out of memory. */
int dense_expm(int n, const double *a, double *out);
/* The same for 4 x 4 and 3 x 3 matrices (the 3 x 3 one padded with a zero row and column,
 * which changes no norm of any power, so the algorithm chooses as for the 3 x 3 matrix). */
void dense_expm4(const double *a, double *out);
void dense_expm3(const double *a, double *out);
/* The zero-order hold over h of x' = a x + b u (a 2 x 2, b 2, row-major): x <- phi x + gamma u,
 * from the exponential of [[a, b], [0, 0]] h (each entry times h, as numpy's aug * h). */
void dense_zoh2(const double *a, const double *b, double h, double *phi, double *gamma);

/* The stabilising solution x (n x n) of the discrete algebraic Riccati equation
 *     A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0
 * (B: n x inputs, R: inputs x inputs) by the structure-preserving doubling algorithm (Chu,
 * Fan, Lin and Wang, 2004): A_0 = A, G_0 = B R^-1 B^T, H_0 = Q, W = I + G_k H_k,
 * A_k+1 = A_k W^-1 A_k, G_k+1 = G_k + A_k W^-1 G_k A_k^T, H_k+1 = H_k + A_k^T H_k W^-1 A_k,
 * H_k -> X quadratically. Where the Python laws call scipy's solve_discrete_are (a generalized
 * Schur method) they refine its solution by Newton's method to rounding
 * (estimator.stabilising_riccati), which doubling's is at: 0, or -1 without convergence (or
 * out of memory). */
#define DENSE_DOUBLING_STEPS 100
int dense_riccati(int n, int inputs, const double *a, const double *b, const double *q,
                  const double *r, double *x);

#endif
