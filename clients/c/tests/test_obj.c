/* The example's OBJ reader: v/f lines, polygons, a/b/c forms, negative indices. */
#include <math.h>
#include <string.h>

#include "obj_reader.h"
#include "testutil.h"

int main(void)
{
    static const char cube[] =
        "# a unit cube with quads, slashes and relative indices\n"
        "o cube\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
        "vt 0 0\nvn 0 0 1\n"
        "f 1 4 3 2\n"
        "f 5/1 6/1 7/1 8/1\n"
        "f 1//1 2//1 6//1 5//1\n"
        "f -7/1/1 -6/1/1 -2/1/1 -3/1/1\r\n" /* 2 3 7 6 */
        "f 3 4 8 7\n"
        "f 4 1 5 8";                        /* no final newline */
    obj_mesh m;
    char err[128];
    shapedb_ctx *ctx = shapedb_ctx_new(NULL);
    shapedb_mass mass;
    CHECK(obj_read_string(cube, sizeof cube - 1, &m, err, sizeof err) == 0, "parse: %s", err);
    CHECK(m.n_vertices == 8 && m.n_faces == 12, "%zu vertices, %zu faces", m.n_vertices, m.n_faces);
    CHECK(m.n_faces == 12 && m.faces[18] == 1 && m.faces[19] == 2 && m.faces[20] == 6, "relative indices");
    CHECK(shapedb_mass_properties(ctx, m.vertices, m.n_vertices, m.faces, m.n_faces, &mass) == SHAPEDB_OK,
          "the cube is closed: %s", shapedb_errstr(ctx));
    CHECK(fabs(mass.volume - 1.0) < 1e-15 && fabs(mass.center[2] - 0.5) < 1e-15, "volume %g", mass.volume);
    obj_free(&m);
    CHECK(obj_read_string("v 0 0 0\nf 1 2 3\n", 16, &m, err, sizeof err) != 0 && strstr(err, "missing"),
          "missing vertex: %s", err);
    CHECK(obj_read_string("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n", 32, &m, err, sizeof err) != 0
              && strstr(err, "line 4"),
          "index 0: %s", err);
    CHECK(obj_read_string("v 0 0\n", 6, &m, err, sizeof err) != 0 && strstr(err, "line 1"), "short vertex: %s", err);
    CHECK(obj_read_string("v 0 0 0\nf -2 1 1\n", 17, &m, err, sizeof err) != 0, "relative before start: %s", err);
    CHECK(obj_read_string("v 0 0 0\nf 1 x 1\n", 16, &m, err, sizeof err) != 0, "not an integer: %s", err);
    CHECK(obj_read_string("v 0 0 0\nf 1 1\n", 14, &m, err, sizeof err) != 0, "two-vertex face: %s", err);
    shapedb_ctx_free(ctx);

    /* Other formats, known by their first bytes or by their names. */
    {
        unsigned char stl[84 + 50];
        const char *f;
        memset(stl, 0, sizeof stl);
        memcpy(stl, "solid header of a binary STL", 28);
        stl[80] = 1;
        f = obj_sniff_format(stl, sizeof stl, (long long)sizeof stl);
        CHECK(f && strcmp(f, "binary STL") == 0, "binary STL with a solid header: %s", f ? f : "NULL");
        f = obj_sniff_format(stl, sizeof stl, -1); /* size unknown: "solid" and NUL bytes */
        CHECK(f && strcmp(f, "binary STL") == 0, "solid and NUL bytes: %s", f ? f : "NULL");
        f = obj_sniff_format(stl + 40, sizeof stl - 40, -1);
        CHECK(f && strcmp(f, "binary data") == 0, "NUL bytes: %s", f ? f : "NULL");
        f = obj_sniff_format((const unsigned char *)"solid x\nfacet normal 0 0 1\n", 27, 27);
        CHECK(f && strcmp(f, "ASCII STL") == 0, "ASCII STL: %s", f ? f : "NULL");
        f = obj_sniff_format((const unsigned char *)"ply\r\nformat binary_little_endian 1.0\r\n", 38, 38);
        CHECK(f && strcmp(f, "PLY") == 0, "PLY: %s", f ? f : "NULL");
        f = obj_sniff_format((const unsigned char *)"ply\nformat binary_little_endian 1.0\nend_header\n\0\0\0", 50, 50);
        CHECK(f && strcmp(f, "PLY") == 0, "binary PLY: %s", f ? f : "NULL");
        f = obj_sniff_format((const unsigned char *)"  COFF\n8 6 0\n", 13, 13);
        CHECK(f && strcmp(f, "OFF") == 0, "COFF: %s", f ? f : "NULL");
        CHECK(obj_sniff_format((const unsigned char *)cube, sizeof cube - 1, -1) == NULL, "the cube is OBJ");
        CHECK(obj_sniff_format((const unsigned char *)"solidity 1\nv 0 0 0\n", 19, 19) == NULL, "solidity");
        CHECK(obj_sniff_format((const unsigned char *)"", 0, 0) == NULL, "an empty file may be OBJ");
        f = obj_format_of_name("dir.v2/Part.STL");
        CHECK(f && strcmp(f, "STL") == 0, "Part.STL: %s", f ? f : "NULL");
        CHECK(obj_format_of_name("a.stl/mesh.obj") == NULL && obj_format_of_name("mesh") == NULL
                  && obj_format_of_name(".stl") == NULL && obj_format_of_name("x.stlx") == NULL,
              "names without another format");
    }
    return tu_finish("test_obj");
}
