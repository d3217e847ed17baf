/* Closed test meshes generated in C (for the fast-path tests). */
#ifndef SHAPEDB_MESHGEN_H
#define SHAPEDB_MESHGEN_H

#include <stddef.h>
#include <stdint.h>

typedef struct tm_mesh {
    double *v;
    int64_t *f;
    size_t nv, nf;
} tm_mesh;

/* Box [-a/2, a/2] x [-b/2, b/2] x [-c/2, c/2], every face an s x s lattice of
 * quads. Vertices on edges are repeated per face (STL-like), as exact copies. */
void tm_box(tm_mesh *m, double a, double b, double c, int s);
/* Closed cylinder of radius r, height h along z, sec sections, rings rows
 * along the side. */
void tm_cylinder(tm_mesh *m, double r, double h, int sec, int rows);
/* UV sphere (rings x segs) mapped by x -> x * (x > 0 ? pos : neg) per axis. */
void tm_ovoid(tm_mesh *m, int rings, int segs, const double pos[3], const double neg[3]);
/* Torus of radii R, r with maj x min quads. */
void tm_torus(tm_mesh *m, double R, double r, int maj, int min);
/* p -> Q p + t for the rotation of the unit quaternion q (normalized here). */
void tm_pose(tm_mesh *m, const double q[4], const double t[3]);
void tm_free(tm_mesh *m);

#endif
