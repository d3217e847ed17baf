/* A small Wavefront OBJ reader for the example and the tests: `v` and `f`
 * lines only; polygons are fan-triangulated; `f a/b/c`, `a//c`, `a/b` and
 * negative (relative) indices are accepted. */
#ifndef SHAPEDB_OBJ_READER_H
#define SHAPEDB_OBJ_READER_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

typedef struct obj_mesh {
    double *vertices;  /* n_vertices x 3 */
    size_t n_vertices;
    int64_t *faces;    /* n_faces x 3, 0-based */
    size_t n_faces;
} obj_mesh;

/* 0 on success; otherwise -1 and a message in err. Free with obj_free. */
int obj_read(FILE *fp, obj_mesh *out, char *err, size_t err_len);
int obj_read_file(const char *path, obj_mesh *out, char *err, size_t err_len);
/* Parse OBJ text held in memory (len bytes). */
int obj_read_string(const char *text, size_t len, obj_mesh *out, char *err, size_t err_len);
void obj_free(obj_mesh *m);

#endif
