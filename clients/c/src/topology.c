/* Components and genus of a closed surface (docs/descriptors.md section 4;
 * shapedb/geometry/topology.py). Integers only: the SDK computes the same. */
#include <stdlib.h>

#include "shapedb.h"
#include "simd.h"
#include "topology.h"

/* Half-edge h = 3 face + corner runs from corner c to corner c + 1 of its face. */
SDB_INLINE uint32_t he_next(uint32_t h)
{
    return h % 3 == 2 ? h - 2 : h + 1;
}

static uint32_t find_root(uint32_t *parent, uint32_t x)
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
    uint32_t *start, *twin, *parent;
    uint64_t *csr; /* per half-edge, by start vertex: end vertex << 32 | half-edge */
    size_t h, k, fans = 0, comps = 0;
    int rc = SHAPEDB_OK;
    if (H >= UINT32_MAX || n >= UINT32_MAX)
        return SHAPEDB_ERR_LIMIT;
    start = calloc(n + 2, sizeof *start);
    twin = malloc((H ? H : 1) * sizeof *twin);
    parent = malloc((m ? m : 1) * sizeof *parent);
    csr = malloc((H ? H : 1) * sizeof *csr);
    if (!start || !twin || !parent || !csr) {
        rc = SHAPEDB_ERR_NOMEM;
        goto done;
    }
    /* counting sort of the half-edges by start vertex: start[v + 1] is v's fill position */
    for (h = 0; h < H; h++)
        start[(size_t)f[h] + 2]++;
    for (k = 2; k <= n + 1; k++)
        start[k] += start[k - 1];
    for (h = 0; h < H; h++)
        csr[start[(size_t)f[h] + 1]++] = (uint64_t)f[3 * (h / 3) + (h % 3 == 2 ? 0 : h % 3 + 1)] << 32 | h;
    /* the opposite of (a -> b) is the half-edge from b that ends at a */
    for (h = 0; h < H; h++) {
        const uint64_t a = (uint64_t)f[h], b = (uint64_t)f[3 * (h / 3) + (h % 3 == 2 ? 0 : h % 3 + 1)];
        uint32_t lo = start[b], hi = start[b + 1];
        while (lo < hi && csr[lo] >> 32 != a)
            lo++;
        if (lo == hi) {
            rc = SHAPEDB_ERR_NOT_WATERTIGHT;
            goto done;
        }
        twin[h] = (uint32_t)csr[lo];
    }
    /* vertex fans: the cycles of h -> next(twin(h)), which turns around h's start vertex
     * (csr is free now: its first H bytes mark the half-edges seen) */
    {
        unsigned char *seen = (unsigned char *)csr;
        for (h = 0; h < H; h++)
            seen[h] = 0;
        for (h = 0; h < H; h++) {
            uint32_t x = (uint32_t)h;
            if (seen[h])
                continue;
            fans++;
            while (!seen[x]) {
                seen[x] = 1;
                x = he_next(twin[x]);
            }
        }
    }
    /* edge-connected components of the faces */
    for (k = 0; k < m; k++)
        parent[k] = (uint32_t)k;
    for (h = 0; h < H; h++) {
        const uint32_t ra = find_root(parent, (uint32_t)(h / 3)), rb = find_root(parent, twin[h] / 3);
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
    free(twin);
    free(parent);
    free(csr);
    return rc;
}
