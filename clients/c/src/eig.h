/* The symmetric 3x3 eigensolver (eig.c). */
#ifndef SHAPEDB_EIG_H
#define SHAPEDB_EIG_H

/* Symmetric 3x3 eigen-decomposition, eigenvalues ascending, eigenvectors as
 * columns of vecs (row-major: vecs[3*i + j] = component i of vector j). */
void sdb_eigh3(const double a[9], double w[3], double vecs[9]);

#endif
