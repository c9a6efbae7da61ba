/* Unpacking the Python runtime a standalone FMU carries as one archive. */
#ifndef UVMS_UNPACK_H
#define UVMS_UNPACK_H

#include <stddef.h>

/* Unpacks the zip `archive` into the new folder `folder`, all or nothing: the members
 * go to a sibling folder first, which is renamed to `folder` once every member is
 * written and its CRC checked. When another process creates `folder` first, that copy
 * is kept. Returns 0, or -1 with one line in `error`. */
int unpack_archive(const char *archive, const char *folder, char *error, size_t size);

#endif
