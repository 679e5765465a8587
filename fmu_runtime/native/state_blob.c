/* The serialized states' header and its checks; see state_blob.h. */
#include "state_blob.h"

#include <math.h>
#include <string.h>


static uint64_t fnv1a(uint64_t hash, const void *data, size_t size) {
    const unsigned char *p = (const unsigned char *)data;
    for (size_t k = 0; k < size; k++) hash = (hash ^ p[k]) * 0x100000001b3ull;
    return hash;
}

uint64_t state_checksum(const StateHeader *header, const void *payload) {
    uint64_t hash = fnv1a(0xcbf29ce484222325ull, header, offsetof(StateHeader, checksum));
    return fnv1a(hash, payload, (size_t)header->payload_size);
}

int one_phase(uint32_t phase, uint32_t valid) {
    return phase != 0 && (phase & (phase - 1)) == 0 && (phase & ~valid) == 0;
}

int guid_field_is(const char field[GUID_SIZE], const char *guid) {
    char expected[GUID_SIZE] = {0};
    strncpy(expected, guid, GUID_SIZE - 1);
    return memcmp(field, expected, GUID_SIZE) == 0;
}

const char *state_problem(const void *data, size_t size, uint32_t format, const char *guid,
                          uint32_t valid, StateHeader *header) {
    if (!data || size < sizeof *header) return "too short to be a state of this FMU";
    memcpy(header, data, sizeof *header);
    const unsigned char *payload = (const unsigned char *)data + sizeof *header;
    if (header->magic != STATE_MAGIC) return "not a serialized state of this FMU";
    if (header->format != format) return "a state of another format version";
    if (header->payload_size != size - sizeof *header)
        return "truncated or padded (its length does not match)";
    if (header->checksum != state_checksum(header, payload))
        return "altered (its checksum does not match)";
    if (!guid_field_is(header->guid, guid))
        return "a state of another build of this FMU (another GUID)";
    if (header->reserved != 0 || !one_phase(header->phase, valid) || !isfinite(header->time))
        return "inconsistent (state or time)";
    return NULL;
}
