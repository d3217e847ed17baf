/* Components and genus of a closed surface (topology.c). */
#ifndef SHAPEDB_TOPOLOGY_H
#define SHAPEDB_TOPOLOGY_H

#include <stddef.h>
#include <stdint.h>

/* Edge-connected components and genus of a closed, consistently oriented,
 * edge-manifold surface (m faces, n vertices): genus = C - chi / 2 with
 * chi = (vertex fans) - E + F. SHAPEDB_ERR_NOT_WATERTIGHT if it is not one,
 * SHAPEDB_ERR_NOMEM. */
int sdb_surface_topology(const int64_t *f, size_t m, size_t n, int64_t *components, int64_t *genus);

#endif
