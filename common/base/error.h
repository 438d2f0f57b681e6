/* Error codes shared by every metrofarm module.
 *
 * A function that can fail returns int: 0 on success or a negative code.
 * libuv's codes (> -4096) pass through unchanged; ours sit below -4096 so
 * one int carries either, and mf_strerror() names both. */
#ifndef MF_BASE_ERROR_H
#define MF_BASE_ERROR_H

#define MF_ERRNO_MAP(X)                                                                            \
    X(NOMEM, "out of memory")                                                                      \
    X(INVAL, "invalid argument")                                                                   \
    X(IO, "input/output error")                                                                    \
    X(SCENE, "invalid scene")                                                                      \
    X(EMBREE, "Embree error")                                                                      \
    X(EXR, "OpenEXR error")                                                                        \
    X(PNG, "PNG error")                                                                            \
    X(PROTO, "protocol error")                                                                     \
    X(TOOBIG, "message too large")                                                                 \
    X(UNSUPPORTED, "unsupported feature")                                                          \
    X(IMAGE, "corrupt or truncated image")                                                         \
    X(CANCELLED, "cancelled")                                                                      \
    X(TLS, "TLS failure")

enum {
    MF_ERRNO_BASE = -5000,
#define MF_ERRNO_ENUM(name, text) MF_E##name,
    MF_ERRNO_MAP(MF_ERRNO_ENUM)
#undef MF_ERRNO_ENUM
        MF_ERRNO_END
};

/* Returns a static string naming the code (ours, libuv's or errno's). */
const char *mf_strerror(int code);

#endif
