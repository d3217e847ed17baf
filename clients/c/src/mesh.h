/* Mesh validation and cleaning, mass properties (mesh.c). */
#ifndef SHAPEDB_MESH_H
#define SHAPEDB_MESH_H

#include <stddef.h>
#include <stdint.h>

#include "shapedb.h"
#include "workspace.h"

/* A cleaned, closed, outward-oriented solid. */
typedef struct sdb_solid {
    double *v;     /* n x 3 */
    size_t n;
    int64_t *f;    /* m x 3 */
    size_t m;
    shapedb_mass mass;
    int closed, hull_fallback, inverted;
    sdb_ws *ws;    /* v and f come from it (NULL: malloc) */
    int v_borrowed; /* v is the caller's vertex array (nothing was merged or dropped): read only */
    int f_borrowed; /* f is the caller's face array (nothing merged, no face dropped, not inverted): read only */
} sdb_solid;

int sdb_prepare_solid(shapedb_ctx *ctx, const double *vertices, size_t nv,
                      const int64_t *faces, size_t nf, sdb_solid *out);
void sdb_solid_free(sdb_solid *s);
/* Mass properties; volume signed. */
void sdb_surface_mass(const double *v, const int64_t *f, size_t m, shapedb_mass *out);

#endif
