#define _POSIX_C_SOURCE 200809L
#include "testutil.h"

#include <dirent.h>
#include <stdlib.h>
#include <string.h>

int tu_failures = 0;
int tu_checks = 0;

int tu_finish(const char *name)
{
    fprintf(stderr, "%s: %d checks, %d failures\n", name, tu_checks, tu_failures);
    return tu_failures ? 1 : 0;
}

uint8_t *tu_read_file(const char *path, size_t *len)
{
    FILE *fp = fopen(path, "rb");
    uint8_t *buf = NULL;
    long n;
    if (!fp)
        return NULL;
    if (fseek(fp, 0, SEEK_END) == 0 && (n = ftell(fp)) >= 0 && fseek(fp, 0, SEEK_SET) == 0) {
        buf = malloc((size_t)n + 1);
        if (buf && fread(buf, 1, (size_t)n, fp) != (size_t)n) {
            free(buf);
            buf = NULL;
        }
        *len = (size_t)n;
    }
    fclose(fp);
    return buf;
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

size_t tu_list_vectors(const char *dir, char ***names)
{
    DIR *d = opendir(dir);
    struct dirent *e;
    size_t n = 0, cap = 0;
    *names = NULL;
    if (!d)
        return 0;
    while ((e = readdir(d))) {
        size_t l = strlen(e->d_name);
        if (l > 8 && strcmp(e->d_name + l - 8, ".msgpack") == 0 && strcmp(e->d_name, "pairs.msgpack") != 0) {
            if (n == cap) {
                cap = cap ? 2 * cap : 32;
                *names = realloc(*names, cap * sizeof **names);
            }
            (*names)[n] = malloc(strlen(dir) + l + 2);
            sprintf((*names)[n], "%s/%s", dir, e->d_name);
            n++;
        }
    }
    closedir(d);
    if (n)
        qsort(*names, n, sizeof **names, cmp_str);
    return n;
}

void tu_free_list(char **names, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++)
        free(names[i]);
    free(names);
}

double *tu_f64(const msgpack_object *map, const char *key, size_t *count)
{
    const msgpack_object *o = sdb_map_get(map, key, NULL);
    shapedb_array_view v;
    double *out;
    if (!o || sdb_decode_array(NULL, SHAPEDB_ERR_ENCODING, o, key, -1, -1, NULL, &v) != SHAPEDB_OK)
        return NULL;
    out = malloc((v.count ? v.count : 1) * sizeof *out);
    if (out && shapedb_array_to_f64(&v, out, v.count) != SHAPEDB_OK) {
        free(out);
        return NULL;
    }
    *count = v.count;
    return out;
}

int64_t *tu_i64(const msgpack_object *map, const char *key, size_t *count)
{
    const msgpack_object *o = sdb_map_get(map, key, NULL);
    shapedb_array_view v;
    int64_t *out;
    if (!o || sdb_decode_array(NULL, SHAPEDB_ERR_ENCODING, o, key, -1, -1, NULL, &v) != SHAPEDB_OK)
        return NULL;
    out = malloc((v.count ? v.count : 1) * sizeof *out);
    if (out && shapedb_array_to_i64(&v, out, v.count) != SHAPEDB_OK) {
        free(out);
        return NULL;
    }
    *count = v.count;
    return out;
}

uint64_t tu_rand(uint64_t *s)
{
    uint64_t x = *s += 0x9e3779b97f4a7c15ULL;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
}
