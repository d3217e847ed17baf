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

/* obj_read_file's answer for a file that holds another mesh format. */
#define OBJ_OTHER_FORMAT (-2)

/* 0 on success; otherwise -1 and a message in err. Free with obj_free. */
int obj_read(FILE *fp, obj_mesh *out, char *err, size_t err_len);
/* As obj_read, and OBJ_OTHER_FORMAT, with "PATH is FORMAT" in err, for a file
 * that holds another format: known by its first bytes (obj_sniff_format), or
 * named by its extension (obj_format_of_name) and holding no OBJ face. */
int obj_read_file(const char *path, obj_mesh *out, char *err, size_t err_len);
/* Parse OBJ text held in memory (len bytes). */
int obj_read_string(const char *text, size_t len, obj_mesh *out, char *err, size_t err_len);
void obj_free(obj_mesh *m);

/* The mesh format other than OBJ that a file's first n bytes show ("binary
 * STL", "ASCII STL", "PLY", "OFF", "binary glTF", ...), or "binary data" for a
 * NUL byte (OBJ is text); NULL when they may be OBJ. size is the file's size
 * in bytes (binary STL is 84 + 50 * its triangle count), or -1 if unknown. */
const char *obj_sniff_format(const unsigned char *head, size_t n, long long size);
/* The format that a file name's extension names ("STL" for x.stl, any case);
 * NULL for .obj and for extensions it does not know. */
const char *obj_format_of_name(const char *path);

#endif
