/* The serialized FMU state of every FMU of this project: a header, then the model's payload.
 * Every byte of the header is covered by the checksum as it was received, the GUID field is
 * the NUL-padded GUID of the build, and the header's phase must be exactly one state of the
 * face that wrote it. Bytes
 * from another build, another format, a truncated, altered or inconsistent copy are refused
 * with fmi2Error and the instance stays as it was. The payload's format is the face's
 * (STATE_FORMAT: the Python slave's JSON in front.h, the standalone models' values in
 * fmi2_model_face.c). */
#ifndef SMARTPLATE_STATE_BLOB_H
#define SMARTPLATE_STATE_BLOB_H

#include <stddef.h>
#include <stdint.h>

#define GUID_SIZE 64
#define STATE_MAGIC 0x53504c54u /* "SPLT" */

typedef struct {
    uint32_t magic;
    uint32_t format;
    uint32_t phase;
    uint32_t reserved;
    double time;
    char guid[GUID_SIZE]; /* the build's GUID */
    uint64_t payload_size;
    uint64_t checksum; /* FNV-1a 64 of the header up to here and the payload */
} StateHeader;

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

uint64_t state_checksum(const StateHeader *header, const void *payload);
/* Whether a recorded phase is exactly one of the face's states (the bits of `valid`). */
int one_phase(uint32_t phase, uint32_t valid);
/* The GUID field holds exactly this build's GUID, NUL-padded: no byte of it is ignored. */
int guid_field_is(const char field[GUID_SIZE], const char *guid);
/* Why `data` is no valid state of `format` for the build `guid` with a phase among the bits
 * of `valid` (its header in *header), or NULL: the checks every face makes before it reads a
 * payload. */
const char *state_problem(const void *data, size_t size, uint32_t format, const char *guid,
                          uint32_t valid, StateHeader *header);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif
