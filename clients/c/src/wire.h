/* The descriptor's msgpack wire form (wire.c; docs/descriptors.md section 5). */
#ifndef SHAPEDB_WIRE_H
#define SHAPEDB_WIRE_H

#include <msgpack.h>

#include "shapedb.h"

/* Decode a descriptor object (already unpacked), fully validated, like
 * shapedb_descriptor_decode; used by the API layer too. */
int sdb_descriptor_from_object(shapedb_ctx *ctx, const msgpack_object *o, shapedb_descriptor **out);

#endif
