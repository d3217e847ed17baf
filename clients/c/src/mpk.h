/* Bounded msgpack decoding on top of msgpack-c, typed arrays, packing into a
 * growing buffer, little-endian loads and stores (mpk.c). */
#ifndef SHAPEDB_MPK_H
#define SHAPEDB_MPK_H

#include <stddef.h>
#include <stdint.h>

#include <msgpack.h>

#include "shapedb.h"

/* Parse exactly one object filling buf[0..len) (no trailing bytes), after a
 * bounds check of every declared length. The object references buf (str and
 * bin are not copied). Free with msgpack_unpacked_destroy. */
int sdb_unpack(shapedb_ctx *ctx, const uint8_t *buf, size_t len,
               msgpack_unpacked *out);
/* Value under a string key of a map object; NULL when absent. *dup set to 1
 * when the key occurs more than once (the caller rejects it). */
const msgpack_object *sdb_map_get(const msgpack_object *map, const char *key, int *dup);
int sdb_str_eq(const msgpack_object *o, const char *s);
/* Number (int or float) to double; 0 on success. */
int sdb_as_double(const msgpack_object *o, double *out);
int sdb_as_int64(const msgpack_object *o, int64_t *out);

/* A decoded typed array. */
int sdb_decode_array(shapedb_ctx *ctx, int errcode, const msgpack_object *o,
                     const char *name, int want_dtype, int want_ndim,
                     const int64_t *want_shape, shapedb_array_view *out);
int sdb_dtype_from_name(const char *s, size_t n);

/* Packing into a growing buffer; allocation failures are remembered. */
typedef struct sdb_out {
    msgpack_sbuffer sb;
    int failed;
} sdb_out;
int sdb_out_write(void *data, const char *buf, size_t len);
void sdb_out_init(sdb_out *o, msgpack_packer *pk);
/* Hand the bytes to the caller (free with free()) or report NOMEM. */
int sdb_out_finish(shapedb_ctx *ctx, sdb_out *o, uint8_t **buf, size_t *len);

/* Packing helpers. */
void sdb_pack_str(msgpack_packer *pk, const char *s);
void sdb_pack_array_f64(msgpack_packer *pk, const double *x, size_t count,
                        const uint64_t *shape, int ndim);
void sdb_pack_array_i64(msgpack_packer *pk, const int64_t *x, size_t count,
                        const uint64_t *shape, int ndim);
void sdb_pack_array_u8(msgpack_packer *pk, const uint8_t *x, size_t count);

/* Little-endian loads and stores. */
double sdb_load_f64(const uint8_t *p);
void sdb_store_f64(uint8_t *p, double x);
int64_t sdb_load_i64(const uint8_t *p);

#endif
