/* Unpacking a zip archive into a new folder (see unpack.h).
 *
 * Only what the build writes is read: stored or deflated members, no zip64, no
 * encryption. zlib is reached through dlopen, so that hosts which never need the
 * unpacked runtime (the host's own Python runs the FMU) need no zlib at all.
 */
#define _GNU_SOURCE
#include "unpack.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <ftw.h>
#include <limits.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

/* The parts of zlib's interface used here, declared without zlib.h: the guard is
 * compiled where zlib's headers may be missing. z_stream follows zlib 1.2's layout. */
typedef struct {
    const unsigned char *next_in;
    unsigned avail_in;
    unsigned long total_in;
    unsigned char *next_out;
    unsigned avail_out;
    unsigned long total_out;
    const char *msg;
    void *state;
    void *zalloc, *zfree, *opaque;
    int data_type;
    unsigned long adler, reserved;
} z_stream_view;

static struct {
    int (*inflateInit2_)(z_stream_view *, int, const char *, int);
    int (*inflate)(z_stream_view *, int);
    int (*inflateEnd)(z_stream_view *);
    unsigned long (*crc32)(unsigned long, const unsigned char *, unsigned);
    const char *(*zlibVersion)(void);
} z;

enum { Z_OK_ = 0, Z_STREAM_END_ = 1, Z_FINISH_ = 4 };

static int fail(char *error, size_t size, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(error, size, format, args);
    va_end(args);
    return -1;
}

static int load_zlib(char *error, size_t size)
{
    if (z.inflate)
        return 0;
    void *library = dlopen("libz.so.1", RTLD_NOW | RTLD_LOCAL);
    if (!library)
        return fail(error, size, "zlib is needed to unpack it: %s", dlerror());
    *(void **)&z.inflateInit2_ = dlsym(library, "inflateInit2_");
    *(void **)&z.inflateEnd = dlsym(library, "inflateEnd");
    *(void **)&z.crc32 = dlsym(library, "crc32");
    *(void **)&z.zlibVersion = dlsym(library, "zlibVersion");
    *(void **)&z.inflate = dlsym(library, "inflate");
    if (!z.inflateInit2_ || !z.inflateEnd || !z.crc32 || !z.zlibVersion || !z.inflate) {
        z.inflate = NULL;
        return fail(error, size, "the zlib of this machine (libz.so.1) lacks inflate");
    }
    return 0;
}

static uint32_t u16(const unsigned char *p) { return p[0] | (uint32_t)p[1] << 8; }
static uint32_t u32(const unsigned char *p) { return u16(p) | u16(p + 2) << 16; }

/* A member's name is a relative path that stays inside the target folder. */
static int safe_name(const char *name, size_t n)
{
    if (n == 0 || name[0] == '/')
        return 0;
    for (size_t k = 0; k < n; k++) {
        if (name[k] == '\0' || name[k] == '\\')
            return 0;
        if ((k == 0 || name[k - 1] == '/') && name[k] == '.' && k + 1 < n
            && name[k + 1] == '.' && (k + 2 == n || name[k + 2] == '/'))
            return 0;
    }
    return 1;
}

static int make_parents(char *path)
{
    for (char *slash = strchr(path + 1, '/'); slash; slash = strchr(slash + 1, '/')) {
        *slash = '\0';
        int made = mkdir(path, 0755) == 0 || errno == EEXIST;
        *slash = '/';
        if (!made)
            return -1;
    }
    return 0;
}

static int write_all(const char *path, const unsigned char *data, size_t n, mode_t mode)
{
    int fd = open(path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
    if (fd < 0)
        return -1;
    while (n > 0) {
        ssize_t done = write(fd, data, n);
        if (done < 0 && errno == EINTR)
            continue;
        if (done <= 0) {
            close(fd);
            return -1;
        }
        data += done;
        n -= (size_t)done;
    }
    return close(fd);
}

static int inflate_member(const unsigned char *in, size_t n_in, unsigned char *out,
                          size_t n_out)
{
    z_stream_view s;
    memset(&s, 0, sizeof s);
    if (z.inflateInit2_(&s, -15, z.zlibVersion(), (int)sizeof s) != Z_OK_)
        return -1;
    s.next_in = in;
    s.avail_in = (unsigned)n_in;
    s.next_out = out;
    s.avail_out = (unsigned)n_out;
    int status = z.inflate(&s, Z_FINISH_);
    size_t produced = s.total_out;
    z.inflateEnd(&s);
    return status == Z_STREAM_END_ && produced == n_out ? 0 : -1;
}

/* One member of the central directory entry at `entry` into `folder`. */
static int unpack_member(const unsigned char *zip, size_t size, const unsigned char *entry,
                         const char *folder, char *error, size_t error_size)
{
    const uint32_t method = u16(entry + 10), crc = u32(entry + 16);
    const size_t packed = u32(entry + 20), unpacked = u32(entry + 24);
    const size_t name_len = u16(entry + 28), local = u32(entry + 42);
    const mode_t mode = (u32(entry + 38) >> 16) & 0777;
    const char *name = (const char *)entry + 46;
    if (!safe_name(name, name_len))
        return fail(error, error_size, "a member's name '%.*s' leaves its folder",
                    (int)name_len, name);
    if (local > size || size - local < 30 || u32(zip + local) != 0x04034b50)
        return fail(error, error_size, "member '%.*s' has no local header", (int)name_len,
                    name);
    const size_t data = local + 30 + u16(zip + local + 26) + u16(zip + local + 28);
    if (data > size || size - data < packed)
        return fail(error, error_size, "member '%.*s' is cut short", (int)name_len, name);

    char path[PATH_MAX];
    if ((size_t)snprintf(path, sizeof path, "%s/%.*s", folder, (int)name_len, name)
        >= sizeof path)
        return fail(error, error_size, "member '%.*s': path too long", (int)name_len, name);
    if (make_parents(path))
        return fail(error, error_size, "cannot create the folders of '%s': %s", path,
                    strerror(errno));
    if (name[name_len - 1] == '/')
        return mkdir(path, 0755) == 0 || errno == EEXIST ? 0
               : fail(error, error_size, "cannot create '%s': %s", path, strerror(errno));

    unsigned char *out = NULL;
    const unsigned char *bytes = zip + data;
    if (method == 8) {
        if (!(out = malloc(unpacked ? unpacked : 1)))
            return fail(error, error_size, "out of memory for member '%.*s'", (int)name_len,
                        name);
        if (inflate_member(bytes, packed, out, unpacked)) {
            free(out);
            return fail(error, error_size, "member '%.*s' is damaged (it does not inflate "
                        "to its size)", (int)name_len, name);
        }
        bytes = out;
    } else if (method != 0 || packed != unpacked) {
        return fail(error, error_size, "member '%.*s' uses compression method %u (stored or "
                    "deflated expected)", (int)name_len, name, (unsigned)method);
    }
    int status = 0;
    if (z.crc32(0, bytes, (unsigned)unpacked) != crc)
        status = fail(error, error_size, "member '%.*s' is damaged (CRC mismatch)",
                      (int)name_len, name);
    else if (write_all(path, bytes, unpacked, mode ? mode : 0644))
        status = fail(error, error_size, "cannot write '%s': %s", path, strerror(errno));
    free(out);
    return status;
}

static int unpack_all(const unsigned char *zip, size_t size, const char *folder,
                      char *error, size_t error_size)
{
    /* The end record is the last 22 bytes, unless the archive has a comment. */
    const unsigned char *end = NULL;
    for (size_t back = 22; back <= size && back <= 22 + 65535 && !end; back++)
        if (u32(zip + size - back) == 0x06054b50)
            end = zip + size - back;
    if (!end)
        return fail(error, error_size, "it is not a zip archive (no end record)");
    const size_t entries = u16(end + 10), directory = u32(end + 16);
    size_t at = directory;
    for (size_t k = 0; k < entries; k++) {
        if (at > size || size - at < 46 || u32(zip + at) != 0x02014b50)
            return fail(error, error_size, "its central directory is damaged");
        const size_t length = 46 + u16(zip + at + 28) + u16(zip + at + 30)
                              + u16(zip + at + 32);
        if (size - at < length)
            return fail(error, error_size, "its central directory is cut short");
        if (unpack_member(zip, size, zip + at, folder, error, error_size))
            return -1;
        at += length;
    }
    return 0;
}

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st, (void)flag, (void)ftw;
    return remove(path);
}

static void remove_tree(const char *path)
{
    nftw(path, remove_entry, 16, FTW_DEPTH | FTW_PHYS);
}

int unpack_archive(const char *archive, const char *folder, char *error, size_t size)
{
    char reason[768] = "";
    int status = -1;
    char partial[PATH_MAX];
    snprintf(partial, sizeof partial, "%s.unpacking-%ld", folder, (long)getpid());
    remove_tree(partial);  /* what an earlier process of the same id left */

    int fd = open(archive, O_RDONLY | O_CLOEXEC);
    struct stat st;
    if (fd < 0 || fstat(fd, &st)) {
        fail(reason, sizeof reason, "%s", strerror(errno));
    } else if (load_zlib(reason, sizeof reason) == 0) {
        void *zip = st.st_size ? mmap(NULL, (size_t)st.st_size, PROT_READ, MAP_PRIVATE, fd, 0)
                               : MAP_FAILED;
        if (zip == MAP_FAILED) {
            fail(reason, sizeof reason, "it is empty or cannot be read: %s", strerror(errno));
        } else {
            if (mkdir(partial, 0755))
                fail(reason, sizeof reason, "cannot create '%s': %s", partial,
                     strerror(errno));
            else
                status = unpack_all(zip, (size_t)st.st_size, partial, reason, sizeof reason);
            munmap(zip, (size_t)st.st_size);
        }
    }
    if (fd >= 0)
        close(fd);
    if (status == 0 && rename(partial, folder)) {
        /* Another process that shares the folder finished first: its copy is used. */
        if (errno != EEXIST && errno != ENOTEMPTY)
            status = fail(reason, sizeof reason, "cannot rename '%s' to '%s': %s", partial,
                          folder, strerror(errno));
    }
    if (status != 0 || access(partial, F_OK) == 0)
        remove_tree(partial);
    if (status != 0)
        snprintf(error, size, "cannot unpack the Python runtime '%s': %s", archive, reason);
    return status;
}
