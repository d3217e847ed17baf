/* Minimal test helpers (plain C, driven by ctest). */
#ifndef SHAPEDB_TESTUTIL_H
#define SHAPEDB_TESTUTIL_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "mpk.h"

extern int tu_failures;
extern int tu_checks;

#define CHECK(cond, ...)                                                     \
    do {                                                                     \
        tu_checks++;                                                         \
        if (!(cond)) {                                                       \
            tu_failures++;                                                   \
            fprintf(stderr, "%s:%d: CHECK(%s) failed: ", __FILE__, __LINE__, #cond); \
            fprintf(stderr, __VA_ARGS__);                                    \
            fprintf(stderr, "\n");                                           \
        }                                                                    \
    } while (0)

/* Exit status: 0 when every check passed. */
int tu_finish(const char *name);

/* Whole file into a malloc'd buffer; NULL on failure. */
uint8_t *tu_read_file(const char *path, size_t *len);

/* Sorted list of the vector files (*.msgpack except pairs.msgpack) in dir;
 * returns the count, fills names (malloc'd strings, free with tu_free_list). */
size_t tu_list_vectors(const char *dir, char ***names);
void tu_free_list(char **names, size_t n);

/* A typed array field of a map, copied out as doubles / int64 (malloc'd). */
double *tu_f64(const msgpack_object *map, const char *key, size_t *count);
int64_t *tu_i64(const msgpack_object *map, const char *key, size_t *count);

/* Deterministic PRNG. */
uint64_t tu_rand(uint64_t *state);

#endif
