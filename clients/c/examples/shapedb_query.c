/* shapedb_query: read an OBJ file, compute its descriptor locally, send it to
 * the service and print the best match. It reads Wavefront OBJ only, and
 * refuses a file in another format by name (STL, PLY, OFF, glTF, ...: see
 * obj_sniff_format); exit status 1 for an input it cannot read, 2 for usage.
 *
 *   shapedb_query [-u URL] [-k kind] [-g grid] [-n] [-m] [-p] mesh.obj
 *     -u  service URL (default $SHAPEDB_URL or http://127.0.0.1:8000)
 *     -k  moment | voxel | improved_voxel (default improved_voxel)
 *     -g  grid size 4..32 (default 10)
 *     -n  "nodes" occupancy instead of "surface"
 *     -m  send the mesh instead (the service validates it; open meshes allowed)
 *     -p  do not ask for the physics blob
 *     -d  only print the local descriptor (no request)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "obj_reader.h"
#include "shapedb.h"

static void usage(void)
{
    fprintf(stderr, "usage: shapedb_query [-u URL] [-k kind] [-g grid] [-n] [-m] [-p] [-d] mesh.obj\n");
}

static void print_matrix(const char *name, const double *T)
{
    int r;
    printf("%s:\n", name);
    for (r = 0; r < 4; r++)
        printf("  [% .9f % .9f % .9f % .9f]\n", T[4 * r], T[4 * r + 1], T[4 * r + 2], T[4 * r + 3]);
}

static void print_key(const char *key, size_t len, void *user)
{
    (void)user;
    printf(" %.*s", (int)len, key);
}

int main(int argc, char **argv)
{
    const char *url = getenv("SHAPEDB_URL"), *path = NULL;
    shapedb_options opt;
    shapedb_match_options mopt;
    int send_mesh = 0, local_only = 0, i, rc;
    char err[256];
    obj_mesh mesh;
    shapedb_ctx *ctx;
    shapedb_descriptor *d = NULL;
    shapedb_result *res = NULL;

    shapedb_options_default(&opt);
    shapedb_match_options_default(&mopt);
    if (!url || !*url)
        url = "http://127.0.0.1:8000";
    for (i = 1; i < argc; i++) {
        if (strcmp(argv[i], "-u") == 0 && i + 1 < argc) {
            url = argv[++i];
        } else if (strcmp(argv[i], "-k") == 0 && i + 1 < argc) {
            int k = shapedb_kind_from_name(argv[++i]);
            if (k < 0) {
                fprintf(stderr, "unknown kind %s\n", argv[i]);
                return 2;
            }
            opt.kind = (shapedb_kind)k;
            mopt.kind = argv[i]; /* for -m: the service describes the mesh */
        } else if (strcmp(argv[i], "-g") == 0 && i + 1 < argc) {
            opt.grid = atoi(argv[++i]);
        } else if (strcmp(argv[i], "-n") == 0) {
            opt.occupancy = SHAPEDB_OCC_NODES;
            mopt.occupancy = "nodes";
        } else if (strcmp(argv[i], "-m") == 0) {
            send_mesh = 1;
        } else if (strcmp(argv[i], "-p") == 0) {
            mopt.include_physics = 0;
        } else if (strcmp(argv[i], "-d") == 0) {
            local_only = 1;
        } else if (argv[i][0] == '-') {
            usage();
            return 2;
        } else {
            path = argv[i];
        }
    }
    if (!path) {
        usage();
        return 2;
    }
    rc = obj_read_file(path, &mesh, err, sizeof err);
    if (rc == OBJ_OTHER_FORMAT) {
        fprintf(stderr, "shapedb_query reads OBJ only: %s\n", err);
        return 1;
    }
    if (rc != 0) {
        fprintf(stderr, "%s: %s\n", path, err);
        return 1;
    }
    ctx = shapedb_ctx_new(url);
    if (!ctx) {
        fprintf(stderr, "out of memory\n");
        obj_free(&mesh);
        return 1;
    }
    printf("mesh: %zu vertices, %zu triangles\n", mesh.n_vertices, mesh.n_faces);
    if (send_mesh) {
        rc = shapedb_match_mesh(ctx, mesh.vertices, mesh.n_vertices, mesh.faces, mesh.n_faces, &mopt, &res);
    } else {
        rc = shapedb_describe(ctx, mesh.vertices, mesh.n_vertices, mesh.faces, mesh.n_faces, &opt, &d);
        if (rc == SHAPEDB_OK) {
            printf("descriptor: %s grid %d %s, %zu frame(s), degenerate %s, volume %.9g, scale %.9g\n",
                   shapedb_kind_name(d->kind), d->grid, shapedb_occupancy_name(d->occupancy), d->n_frames,
                   shapedb_degenerate_name(d->degenerate), d->volume, d->scale);
            printf("moments: %.9g %.9g %.9g\n", d->moments[0], d->moments[1], d->moments[2]);
            if (!local_only)
                rc = shapedb_match_descriptor(ctx, d, &mopt, &res);
        }
    }
    if (rc != SHAPEDB_OK) {
        fprintf(stderr, "error %s (%d): %s\n", shapedb_status_name(rc), rc, shapedb_errstr(ctx));
    } else if (res) {
        printf("entry_id: %lld\n", (long long)res->entry_id);
        printf("distance: %.9g (query frame %lld)\n", res->distance, (long long)res->frame);
        printf("kind: %s, scale: %.9g, database: %s %s\n", res->kind, res->scale, res->database_name,
               res->database_version);
        print_matrix("T", res->T);
        print_matrix("T_inv", res->T_inv);
        if (res->physics) {
            printf("physics: %zu bytes, keys:", res->physics_len);
            if (shapedb_blob_keys(ctx, res->physics, res->physics_len, NULL, print_key, NULL) != SHAPEDB_OK)
                printf(" (unreadable: %s)", shapedb_errstr(ctx));
            printf("\n");
        }
    }
    shapedb_result_free(res);
    shapedb_descriptor_free(d);
    shapedb_ctx_free(ctx);
    obj_free(&mesh);
    return rc == SHAPEDB_OK ? 0 : 1;
}
