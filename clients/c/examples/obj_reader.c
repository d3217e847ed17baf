/* A small Wavefront OBJ reader (see obj_reader.h). */
#include "obj_reader.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

typedef struct grow {
    void *data;
    size_t len, cap, item;
} grow;

static int grow_push(grow *g, const void *x, size_t n)
{
    if (g->len + n > g->cap) {
        size_t cap = g->cap ? g->cap : 256;
        void *p;
        while (cap < g->len + n)
            cap *= 2;
        p = realloc(g->data, cap * g->item);
        if (!p)
            return -1;
        g->data = p;
        g->cap = cap;
    }
    memcpy((char *)g->data + g->len * g->item, x, n * g->item);
    g->len += n;
    return 0;
}

static int is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\v' || c == '\f';
}

typedef struct parser {
    grow v, f, poly;
    size_t line;
    char *err;
    size_t err_len;
} parser;

static int fail(parser *p, const char *msg)
{
    if (p->err && p->err_len)
        snprintf(p->err, p->err_len, "line %zu: %s", p->line, msg);
    return -1;
}

/* One line (NUL-terminated, no newline). */
static int parse_line(parser *p, char *s)
{
    char *end;
    while (is_space(*s))
        s++;
    if (s[0] == 'v' && is_space(s[1])) {
        double xyz[3];
        int k;
        s++;
        for (k = 0; k < 3; k++) {
            errno = 0;
            xyz[k] = strtod(s, &end);
            if (end == s)
                return fail(p, "a vertex needs 3 coordinates");
            s = end;
        }
        return grow_push(&p->v, xyz, 3) ? fail(p, "out of memory") : 0;
    }
    if (s[0] == 'f' && is_space(s[1])) {
        size_t k, nv = p->v.len / 3;
        p->poly.len = 0;
        s++;
        for (;;) {
            long long idx;
            int64_t i;
            while (is_space(*s))
                s++;
            if (!*s || *s == '#')
                break;
            errno = 0;
            idx = strtoll(s, &end, 10);
            if (end == s || errno)
                return fail(p, "a face index is not an integer");
            s = end;
            while (*s && !is_space(*s)) { /* skip /vt/vn */
                if (*s != '/' && !(*s >= '0' && *s <= '9') && *s != '-')
                    return fail(p, "malformed face element");
                s++;
            }
            if (idx == 0)
                return fail(p, "face index 0 (OBJ indices start at 1)");
            if (idx < 0) {
                if ((unsigned long long)(-idx) > nv)
                    return fail(p, "relative face index before the first vertex");
                i = (int64_t)nv + idx;
            } else {
                i = (int64_t)idx - 1;
            }
            if (grow_push(&p->poly, &i, 1))
                return fail(p, "out of memory");
        }
        if (p->poly.len < 3)
            return fail(p, "a face needs at least 3 vertices");
        for (k = 1; k + 1 < p->poly.len; k++) {
            const int64_t *q = p->poly.data;
            int64_t tri[3];
            tri[0] = q[0];
            tri[1] = q[k];
            tri[2] = q[k + 1];
            if (grow_push(&p->f, tri, 3))
                return fail(p, "out of memory");
        }
    }
    return 0; /* other statements are ignored */
}

static int finish(parser *p, obj_mesh *out)
{
    size_t i, nv = p->v.len / 3;
    const int64_t *f = p->f.data;
    for (i = 0; i < p->f.len; i++)
        if (f[i] < 0 || (size_t)f[i] >= nv) {
            p->line = 0;
            fail(p, "a face index refers to a missing vertex");
            return -1;
        }
    out->vertices = p->v.data;
    out->n_vertices = nv;
    out->faces = p->f.data;
    out->n_faces = p->f.len / 3;
    free(p->poly.data);
    return 0;
}

static void init(parser *p, char *err, size_t err_len)
{
    memset(p, 0, sizeof *p);
    p->v.item = sizeof(double);
    p->f.item = sizeof(int64_t);
    p->poly.item = sizeof(int64_t);
    p->err = err;
    p->err_len = err_len;
    if (err && err_len)
        err[0] = '\0';
}

static void cleanup(parser *p)
{
    free(p->v.data);
    free(p->f.data);
    free(p->poly.data);
}

/* Parse pre (npre bytes already read), then the rest of fp. */
static int read_stream(const unsigned char *pre, size_t npre, FILE *fp, obj_mesh *out, char *err, size_t err_len)
{
    parser p;
    char *line = NULL;
    size_t cap = 0, len = 0, ipre = 0;
    int c, rc = 0;
    memset(out, 0, sizeof *out);
    init(&p, err, err_len);
    for (;;) {
        c = ipre < npre ? pre[ipre++] : fgetc(fp);
        if (c == EOF || c == '\n') {
            if (len || c == '\n') {
                p.line++;
                if (!line && !(line = malloc(cap = 256))) {
                    rc = fail(&p, "out of memory");
                    break;
                }
                line[len] = '\0';
                if ((rc = parse_line(&p, line)) != 0)
                    break;
                len = 0;
            }
            if (c == EOF)
                break;
            continue;
        }
        if (len + 1 >= cap) {
            char *q = realloc(line, cap = cap ? 2 * cap : 256);
            if (!q) {
                rc = fail(&p, "out of memory");
                break;
            }
            line = q;
        }
        line[len++] = (char)c;
    }
    free(line);
    if (rc == 0 && ferror(fp))
        rc = fail(&p, "read error");
    if (rc == 0 && (rc = finish(&p, out)) == 0)
        return 0;
    cleanup(&p);
    memset(out, 0, sizeof *out);
    return -1;
}

int obj_read(FILE *fp, obj_mesh *out, char *err, size_t err_len)
{
    return read_stream(NULL, 0, fp, out, err, err_len);
}

/* Bytes sniffed at the start of a file. */
#define SNIFF_BYTES 512

static int starts_with(const unsigned char *s, size_t n, const char *prefix)
{
    size_t k = strlen(prefix);
    return n >= k && memcmp(s, prefix, k) == 0;
}

/* A magic prefix and the format it names. */
typedef struct magic {
    const char *prefix, *format;
} magic;

/* At the very start of the file (before a byte order mark or blanks). */
static const magic BINARY_MAGIC[] = {
    {"glTF", "binary glTF"},
    {"Kaydara FBX Binary", "binary FBX"},
    {"PK\003\004", "a ZIP archive (as 3MF and USDZ are)"},
};
/* After a byte order mark and blanks, and after STL, PLY and OFF. */
static const magic TEXT_MAGIC[] = {
    {"ISO-10303-21", "STEP"},
    {"#VRML", "VRML"},
    {"; FBX", "ASCII FBX"},
    {"<", "XML (as COLLADA and X3D are)"},
    {"{", "JSON (as glTF is)"},
};

/* The format of the first of the count magics that s (n bytes) starts with, or NULL. */
static const char *match_magic(const unsigned char *s, size_t n, const magic *table, size_t count)
{
    size_t i;
    for (i = 0; i < count; i++)
        if (starts_with(s, n, table[i].prefix))
            return table[i].format;
    return NULL;
}

const char *obj_sniff_format(const unsigned char *head, size_t n, long long size)
{
    size_t i = 0, t;
    const char *format;
    if (n >= 84 && size >= 84) {
        unsigned long long count = (unsigned long long)head[80] | (unsigned long long)head[81] << 8
                                   | (unsigned long long)head[82] << 16 | (unsigned long long)head[83] << 24;
        if ((unsigned long long)size == 84 + 50 * count)
            return "binary STL"; /* its 80-byte header may well begin with "solid" */
    }
    if ((format = match_magic(head, n, BINARY_MAGIC, sizeof BINARY_MAGIC / sizeof BINARY_MAGIC[0])))
        return format;
    if (starts_with(head, n, "\xef\xbb\xbf"))
        i = 3; /* a UTF-8 byte order mark */
    while (i < n && is_space((char)head[i]))
        i++;
    head += i;
    n -= i;
    if (starts_with(head, n, "solid") && (n == 5 || is_space((char)head[5])))
        return memchr(head, '\0', n) ? "binary STL" : "ASCII STL";
    if (starts_with(head, n, "ply") && n > 3 && (head[3] == '\n' || head[3] == '\r'))
        return "PLY";
    for (t = 0; t < n && t < 8 && !is_space((char)head[t]); t++)
        ;
    if (t >= 3 && t <= 6 && (t == n || is_space((char)head[t])) && memcmp(head + t - 3, "OFF", 3) == 0)
        return "OFF"; /* OFF, COFF, NOFF, STOFF, 4OFF, ... */
    if ((format = match_magic(head, n, TEXT_MAGIC, sizeof TEXT_MAGIC / sizeof TEXT_MAGIC[0])))
        return format;
    return memchr(head, '\0', n) ? "binary data" : NULL;
}

const char *obj_format_of_name(const char *path)
{
    static const char *const names[][2] = {
        {"stl", "STL"}, {"ply", "PLY"}, {"off", "OFF"}, {"glb", "binary glTF"}, {"gltf", "glTF"},
        {"3mf", "3MF"}, {"fbx", "FBX"}, {"dae", "COLLADA"}, {"3ds", "3DS"}, {"step", "STEP"},
        {"stp", "STEP"}, {"iges", "IGES"}, {"igs", "IGES"}, {"wrl", "VRML"}, {"x3d", "X3D"},
        {"usd", "USD"}, {"usda", "USD"}, {"usdc", "USD"}, {"usdz", "USD"}, {"blend", "Blender"},
        {"dxf", "DXF"}, {"amf", "AMF"}, {"msh", "a Gmsh mesh"}, {"vtk", "VTK"}, {"vtu", "VTK"},
    };
    const char *base = strrchr(path, '/'), *dot;
    size_t i, k;
    base = base ? base + 1 : path;
    dot = strrchr(base, '.');
    if (!dot || dot == base)
        return NULL;
    dot++;
    for (i = 0; i < sizeof names / sizeof names[0]; i++) {
        const char *e = names[i][0];
        for (k = 0; e[k] && dot[k] && (dot[k] | 0x20) == e[k]; k++)
            ;
        if (!e[k] && !dot[k])
            return names[i][1];
    }
    return NULL;
}

static int other_format(const char *path, const char *format, const char *how, char *err, size_t err_len)
{
    if (err && err_len)
        snprintf(err, err_len, "%s is %s%s", path, format, how);
    return OBJ_OTHER_FORMAT;
}

int obj_read_file(const char *path, obj_mesh *out, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "rb");
    unsigned char head[SNIFF_BYTES];
    const char *format;
    long long size = -1;
    size_t n;
    int rc;
    memset(out, 0, sizeof *out);
    if (!fp) {
        if (err && err_len)
            snprintf(err, err_len, "cannot open %s", path);
        return -1;
    }
    n = fread(head, 1, sizeof head, fp);
    if (fseek(fp, 0, SEEK_END) == 0) { /* a regular file: its size, then back */
        long end = ftell(fp);
        size = end;
        if (fseek(fp, (long)n, SEEK_SET) != 0)
            size = -2;
    }
    if (size == -2 || ferror(fp)) {
        fclose(fp);
        if (err && err_len)
            snprintf(err, err_len, "cannot read %s", path);
        return -1;
    }
    format = obj_sniff_format(head, n, size);
    if (format) {
        fclose(fp);
        return other_format(path, format, "", err, err_len);
    }
    rc = read_stream(head, n, fp, out, err, err_len);
    fclose(fp);
    if (rc == 0 && out->n_faces == 0 && (format = obj_format_of_name(path)) != NULL) {
        obj_free(out);
        return other_format(path, format, " (by its name; it holds no OBJ face)", err, err_len);
    }
    return rc;
}

int obj_read_string(const char *text, size_t len, obj_mesh *out, char *err, size_t err_len)
{
    parser p;
    size_t i = 0;
    char *buf = malloc(len + 1);
    int rc = 0;
    memset(out, 0, sizeof *out);
    init(&p, err, err_len);
    if (!buf)
        return fail(&p, "out of memory");
    memcpy(buf, text, len);
    buf[len] = '\0';
    while (i < len && rc == 0) {
        size_t j = i;
        while (j < len && buf[j] != '\n')
            j++;
        buf[j] = '\0';
        p.line++;
        rc = parse_line(&p, buf + i);
        i = j + 1;
    }
    free(buf);
    if (rc == 0 && (rc = finish(&p, out)) == 0)
        return 0;
    cleanup(&p);
    memset(out, 0, sizeof *out);
    return -1;
}

void obj_free(obj_mesh *m)
{
    if (m) {
        free(m->vertices);
        free(m->faces);
        memset(m, 0, sizeof *m);
    }
}
