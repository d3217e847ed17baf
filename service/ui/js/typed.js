// The SDK's typed arrays {dtype, shape, data} (docs/descriptors.md section 5) as JavaScript
// typed arrays. data: raw bytes (msgpack bin, a Uint8Array) or base64 text (JSON).
const CTORS = {
  "<f8": Float64Array, "<f4": Float32Array, "<i8": BigInt64Array, "<i4": Int32Array,
  "<u4": Uint32Array, "|u1": Uint8Array,
};

function bytesOf(data) {
  if (typeof data === "string") return Uint8Array.from(atob(data), (c) => c.charCodeAt(0));
  return data.slice(); // a copy, aligned for the typed array view
}

/** {values, shape}: values a Float64Array, Float32Array, Int32Array, Uint32Array or Uint8Array
 * (int64 comes back as Float64Array); shape the array's shape. Nested lists are flattened. */
export function typed(a) {
  if (Array.isArray(a)) {
    const shape = [];
    for (let x = a; Array.isArray(x); x = x[0]) shape.push(x.length);
    return { values: Float64Array.from(a.flat(Infinity)), shape };
  }
  const Ctor = CTORS[a.dtype];
  if (!Ctor) throw new Error(`unknown dtype ${a.dtype}`);
  const raw = bytesOf(a.data);
  const view = new Ctor(raw.buffer, 0, raw.byteLength / Ctor.BYTES_PER_ELEMENT);
  const values = Ctor === BigInt64Array ? Float64Array.from(view, Number) : view;
  return { values, shape: a.shape };
}

/** The typed array as nested plain lists (small arrays: vectors, 3 x 3 matrices). */
export function nested(a) {
  const { values, shape } = typed(a);
  if (shape.length <= 1) return Array.from(values);
  const [rows, cols] = shape;
  return Array.from({ length: rows }, (_, i) => Array.from(values.subarray(i * cols, (i + 1) * cols)));
}
