/* How the hot loops are compiled. They are built for several instruction
 * sets (GCC function multiversioning, chosen at load time). Every variant
 * performs the same IEEE operations in the same order (no FMA:
 * -ffp-contract=off; reductions use a fixed number of lanes whatever the
 * vector width), so the results are identical on every path; only the speed
 * differs. */
#ifndef SHAPEDB_SIMD_H
#define SHAPEDB_SIMD_H

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && __GNUC__ >= 8 \
    && !defined(SHAPEDB_NO_CLONES)
#define SDB_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define SDB_CLONES
#endif
#if defined(__GNUC__)
#define SDB_INLINE static inline __attribute__((always_inline))
#else
#define SDB_INLINE static inline
#endif
/* Lanes of the partial sums of sample statistics (fixed: results do not
 * depend on the vector width). */
#define SDB_LANES 8

#endif
