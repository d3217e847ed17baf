/* LD_PRELOAD shim of the disk-fault tests: calls on a file named data.mdb fail with the errno
 * SHAPEDB_FAULT_ERRNO once SHAPEDB_FAULT_AFTER of them have succeeded, and every one after (a disk that
 * stays full or broken). The calls are the writes (write, pwrite, writev, pwritev), or the syncs (fsync,
 * fdatasync) when SHAPEDB_FAULT_ON is "sync". Other files, and the other kind of call, go through.
 * Build: cc -shared -fPIC -o shim.so this.c -ldl */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

static long writes_done = 0;

static int refused_call(int fd, int is_sync) {
    const char *after = getenv("SHAPEDB_FAULT_AFTER");
    const char *on = getenv("SHAPEDB_FAULT_ON");
    const char *code = getenv("SHAPEDB_FAULT_ERRNO");
    char link[64], target[4096];
    ssize_t n;
    if (after == NULL || code == NULL) return 0;
    if ((on != NULL && strcmp(on, "sync") == 0) != is_sync) return 0;
    snprintf(link, sizeof link, "/proc/self/fd/%d", fd);
    n = readlink(link, target, sizeof target - 1);
    if (n < 9) return 0;
    target[n] = '\0';
    if (strcmp(target + n - 9, "/data.mdb") != 0) return 0;
    if (writes_done < atol(after)) {
        writes_done++;
        return 0;
    }
    errno = atoi(code);
    return 1;
}

static int refused(int fd) { return refused_call(fd, 0); }

int fsync(int fd) {
    static int (*real)(int);
    if (!real) real = (int (*)(int))dlsym(RTLD_NEXT, "fsync");
    if (refused_call(fd, 1)) return -1;
    return real(fd);
}

int fdatasync(int fd) {
    static int (*real)(int);
    if (!real) real = (int (*)(int))dlsym(RTLD_NEXT, "fdatasync");
    if (refused_call(fd, 1)) return -1;
    return real(fd);
}

ssize_t write(int fd, const void *buf, size_t count) {
    static ssize_t (*real)(int, const void *, size_t);
    if (!real) real = (ssize_t (*)(int, const void *, size_t))dlsym(RTLD_NEXT, "write");
    if (refused(fd)) return -1;
    return real(fd, buf, count);
}

ssize_t pwrite(int fd, const void *buf, size_t count, off_t offset) {
    static ssize_t (*real)(int, const void *, size_t, off_t);
    if (!real) real = (ssize_t (*)(int, const void *, size_t, off_t))dlsym(RTLD_NEXT, "pwrite");
    if (refused(fd)) return -1;
    return real(fd, buf, count, offset);
}

ssize_t pwrite64(int fd, const void *buf, size_t count, off_t offset) {
    static ssize_t (*real)(int, const void *, size_t, off_t);
    if (!real) real = (ssize_t (*)(int, const void *, size_t, off_t))dlsym(RTLD_NEXT, "pwrite64");
    if (refused(fd)) return -1;
    return real(fd, buf, count, offset);
}

ssize_t writev(int fd, const struct iovec *iov, int iovcnt) {
    static ssize_t (*real)(int, const struct iovec *, int);
    if (!real) real = (ssize_t (*)(int, const struct iovec *, int))dlsym(RTLD_NEXT, "writev");
    if (refused(fd)) return -1;
    return real(fd, iov, iovcnt);
}

ssize_t pwritev(int fd, const struct iovec *iov, int iovcnt, off_t offset) {
    static ssize_t (*real)(int, const struct iovec *, int, off_t);
    if (!real) real = (ssize_t (*)(int, const struct iovec *, int, off_t))dlsym(RTLD_NEXT, "pwritev");
    if (refused(fd)) return -1;
    return real(fd, iov, iovcnt, offset);
}
