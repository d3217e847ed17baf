/* shapedb_query refuses a mesh format other than OBJ by name, with a non-zero
 * exit status, and reads OBJ (whatever its extension) as before.
 * Usage: test_query_cli PATH_TO_SHAPEDB_QUERY (runs in a scratch directory). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "testutil.h"

static const char *query;

static const char tetra_obj[] = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

static void write_file(const char *path, const void *data, size_t len)
{
    FILE *fp = fopen(path, "wb");
    CHECK(fp != NULL, "cannot create %s", path);
    if (fp) {
        CHECK(fwrite(data, 1, len, fp) == len, "cannot write %s", path);
        fclose(fp);
    }
}

static void write_text(const char *path, const char *text)
{
    write_file(path, text, strlen(text));
}

static void put_f32(unsigned char *p, float x)
{
    memcpy(p, &x, 4); /* the test machines are little-endian, as STL is */
}

/* A binary STL of the unit tetrahedron whose 80-byte header begins "solid". */
static size_t binary_stl(unsigned char *buf)
{
    static const float tri[4][9] = {{0, 0, 0, 0, 1, 0, 1, 0, 0}, {0, 0, 0, 1, 0, 0, 0, 0, 1},
                                    {0, 0, 0, 0, 0, 1, 0, 1, 0}, {1, 0, 0, 0, 1, 0, 0, 0, 1}};
    size_t i, k, at = 84;
    memset(buf, ' ', 80);
    memcpy(buf, "solid tetra exported by a CAD tool", 34);
    buf[80] = 4;
    buf[81] = buf[82] = buf[83] = 0;
    for (i = 0; i < 4; i++) {
        for (k = 0; k < 3; k++)
            put_f32(buf + at + 4 * k, 0.0f); /* normal */
        for (k = 0; k < 9; k++)
            put_f32(buf + at + 12 + 4 * k, tri[i][k]);
        buf[at + 48] = buf[at + 49] = 0;
        at += 50;
    }
    return at;
}

/* Run shapedb_query -d on path; its exit status (0 or not) and stderr. */
static int run(const char *path, char *stderr_text, size_t cap)
{
    char cmd[1024];
    FILE *fp;
    size_t n = 0;
    int rc;
    snprintf(cmd, sizeof cmd, "\"%s\" -d \"%s\" >query_cli.out 2>query_cli.err", query, path);
    rc = system(cmd);
    stderr_text[0] = '\0';
    if ((fp = fopen("query_cli.err", "rb")) != NULL) {
        n = fread(stderr_text, 1, cap - 1, fp);
        fclose(fp);
    }
    stderr_text[n] = '\0';
    return rc;
}

static void refused(const char *path, const char *format)
{
    char text[1024], want[512];
    int rc = run(path, text, sizeof text);
    snprintf(want, sizeof want, "shapedb_query reads OBJ only: %s is %s", path, format);
    CHECK(rc != 0, "%s: exit status 0", path);
    CHECK(strstr(text, want) != NULL, "%s: want \"%s\", stderr: %s", path, want, text);
    CHECK(strstr(text, "the mesh is empty") == NULL, "%s: stderr: %s", path, text);
}

int main(int argc, char **argv)
{
    unsigned char stl[84 + 4 * 50];
    char text[1024];
    size_t n;
    if (argc < 2) {
        fprintf(stderr, "usage: test_query_cli PATH_TO_SHAPEDB_QUERY\n");
        return 2;
    }
    query = argv[1];
    n = binary_stl(stl);
    write_file("cli_binary.stl", stl, n);
    write_file("cli_binary_misnamed.obj", stl, n);
    write_text("cli_ascii.stl", "solid t\n facet normal 0 0 -1\n  outer loop\n   vertex 0 0 0\n"
               "   vertex 0 1 0\n   vertex 1 0 0\n  endloop\n endfacet\nendsolid t\n");
    write_text("cli_mesh.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n");
    write_text("cli_mesh.off", "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n");
    write_file("cli_mesh.glb", "glTF\002\000\000\000", 8);
    write_text("cli_empty.stl", "");
    refused("cli_binary.stl", "binary STL");
    refused("cli_binary_misnamed.obj", "binary STL");
    refused("cli_ascii.stl", "ASCII STL");
    refused("cli_mesh.ply", "PLY");
    refused("cli_mesh.off", "OFF");
    refused("cli_mesh.glb", "binary glTF");
    refused("cli_empty.stl", "STL (by its name");

    /* OBJ text is read whatever the file is called. */
    write_text("cli_tetra.obj", tetra_obj);
    write_text("cli_tetra_named.stl", tetra_obj);
    CHECK(run("cli_tetra.obj", text, sizeof text) == 0, "cli_tetra.obj: %s", text);
    CHECK(run("cli_tetra_named.stl", text, sizeof text) == 0, "cli_tetra_named.stl: %s", text);
    /* An empty OBJ is still the library's typed error. */
    write_text("cli_empty.obj", "# nothing\n");
    CHECK(run("cli_empty.obj", text, sizeof text) != 0 && strstr(text, "the mesh is empty"),
          "cli_empty.obj: %s", text);
    return tu_finish("test_query_cli");
}
