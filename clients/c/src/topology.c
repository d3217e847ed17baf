/* Components and genus of a closed surface (docs/descriptors.md section 4;
 * shapedb/geometry/topology.py). Integers only: the SDK computes the same. */
#include <stdlib.h>

#include "internal.h"

/* End vertex of half-edge h = 3 face + corner (from corner c to c + 1). */
SDB_INLINE uint32_t he_end(const int64_t *f, size_t h)
{
    return (uint32_t)f[3 * (h / 3) + (h % 3 + 1) % 3];
}

static size_t find_root(size_t *parent, size_t x)
{
    while (parent[x] != x) {
        parent[x] = parent[parent[x]]; /* path halving */
        x = parent[x];
    }
    return x;
}

int sdb_surface_topology(const int64_t *f, size_t m, size_t n, int64_t *components, int64_t *genus)
{
    const size_t H = 3 * m;
    size_t *start = calloc(n + 1, sizeof *start), *by_start = malloc((H ? H : 1) * sizeof *by_start);
    size_t *twin = malloc((H ? H : 1) * sizeof *twin), *parent = malloc((m ? m : 1) * sizeof *parent);
    unsigned char *seen = calloc(H ? H : 1, 1);
    size_t h, k, fans = 0, comps = 0;
    int rc = SHAPEDB_OK;
    if (!start || !by_start || !twin || !parent || !seen) {
        rc = SHAPEDB_ERR_NOMEM;
        goto done;
    }
    /* half-edges by start vertex (CSR) */
    for (h = 0; h < H; h++)
        start[(size_t)f[h] + 1]++;
    for (k = 1; k <= n; k++)
        start[k] += start[k - 1];
    {
        size_t *fill = malloc((n ? n : 1) * sizeof *fill);
        if (!fill) {
            rc = SHAPEDB_ERR_NOMEM;
            goto done;
        }
        for (k = 0; k < n; k++)
            fill[k] = start[k];
        for (h = 0; h < H; h++)
            by_start[fill[(size_t)f[h]]++] = h;
        free(fill);
    }
    /* the opposite of (a -> b) is the half-edge from b that ends at a */
    for (h = 0; h < H; h++) {
        const uint32_t a = (uint32_t)f[h], b = he_end(f, h);
        size_t found = H;
        for (k = start[b]; k < start[b + 1] && found == H; k++)
            if (he_end(f, by_start[k]) == a)
                found = by_start[k];
        if (found == H) {
            rc = SHAPEDB_ERR_NOT_WATERTIGHT;
            goto done;
        }
        twin[h] = found;
    }
    /* vertex fans: the cycles of h -> next(twin(h)), which turns around h's start vertex */
    for (h = 0; h < H; h++) {
        size_t x = h;
        if (seen[h])
            continue;
        fans++;
        while (!seen[x]) {
            const size_t t = twin[x];
            seen[x] = 1;
            x = 3 * (t / 3) + (t % 3 + 1) % 3;
        }
    }
    /* edge-connected components of the faces */
    for (k = 0; k < m; k++)
        parent[k] = k;
    for (h = 0; h < H; h++) {
        const size_t ra = find_root(parent, h / 3), rb = find_root(parent, twin[h] / 3);
        if (ra != rb)
            parent[ra > rb ? ra : rb] = ra < rb ? ra : rb;
    }
    for (k = 0; k < m; k++)
        comps += parent[k] == k;
    {
        /* 2 chi = 2 (V* - 3m/2 + m); every closed orientable component has an even chi */
        const int64_t chi2 = 2 * (int64_t)fans - (int64_t)m;
        if (chi2 % 4 != 0) {
            rc = SHAPEDB_ERR_NOT_WATERTIGHT;
            goto done;
        }
        *components = (int64_t)comps;
        *genus = (int64_t)comps - chi2 / 4;
    }
done:
    free(start);
    free(by_start);
    free(twin);
    free(parent);
    free(seen);
    return rc;
}
