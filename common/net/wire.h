/* What the protocol's messages mean in the engine's terms, written once
 * for every end of a connection: RenderSetup <-> the chains' setup,
 * JobOptions <-> the engine's options, and the names the protocol, the
 * reports and the command line share (algorithms, kernels, MIS, samplers,
 * job states, stop reasons), each an X-macro table of (value, name).
 * Pure: no I/O, no allocation. Strings a conversion puts into a message
 * point into these tables (static storage); a message a conversion reads
 * is borrowed. */
#ifndef MF_NET_WIRE_H
#define MF_NET_WIRE_H

#include <stddef.h>

#include "engine/engine.h"
#include "net/frame.h"
#include "render/runner.h"

#define MF_WIRE_ALGOS(X) X(MF_ALGO_PT, "pt") X(MF_ALGO_BDPT, "bdpt")
#define MF_WIRE_KINDS(X) X(MF_MLT_PSSMLT, "pssmlt") X(MF_MLT_MMLT, "mmlt")
#define MF_WIRE_KERNELS(X) X(MF_PSS_KELEMEN, "kelemen") X(MF_PSS_GAUSSIAN, "gaussian")
#define MF_WIRE_MIS(X) X(MF_MIS_POWER, "power") X(MF_MIS_BALANCE, "balance")
#define MF_WIRE_SAMPLERS(X) X(MF_SAMPLER_SOBOL, "sobol") X(MF_SAMPLER_INDEPENDENT, "independent")
#define MF_WIRE_CAUSTICS(X)                                                                        \
    X(MF_CAUSTICS_AUTO, "auto") X(MF_CAUSTICS_ON, "on") X(MF_CAUSTICS_OFF, "off")

/* A job's state in JobStatus.state, in the order of its life (a state at
 * or past DONE has ended). */
#define MF_WIRE_JOB_STATES(X)                                                                      \
    X(MF_WIRE_JOB_QUEUED, "queued")                                                                \
    X(MF_WIRE_JOB_POOL, "pool")                                                                    \
    X(MF_WIRE_JOB_RUNNING, "running")                                                              \
    X(MF_WIRE_JOB_DONE, "done")                                                                    \
    X(MF_WIRE_JOB_FAILED, "failed")                                                                \
    X(MF_WIRE_JOB_CANCELLED, "cancelled")
#define MF_WIRE_ENUM(value, name) value,
enum mf_wire_job_state { MF_WIRE_JOB_STATES(MF_WIRE_ENUM) };
#undef MF_WIRE_ENUM

/* Why a job stopped: JobStatus.stop's token, and the message a finished
 * job's status carries. */
#define MF_WIRE_STOPS(X)                                                                           \
    X(MF_STOP_MUTATIONS, "mutations", "mutation budget reached")                                   \
    X(MF_STOP_TIME, "time", "time budget reached")                                                 \
    X(MF_STOP_CONVERGED, "converged", "converged")                                                 \
    X(MF_STOP_NO_LIGHT, "no_light", "no light reaches the camera")

/* Each table's name of a value (NULL for a value not in it), and the
 * value of a name: 0, or MF_EINVAL for a name not in it (NULL included),
 * leaving *out as it was. */
const char *mf_wire_algo_name(enum mf_algo v);
int mf_wire_algo_parse(const char *name, enum mf_algo *out);
const char *mf_wire_kind_name(enum mf_mlt_kind v);
int mf_wire_kind_parse(const char *name, enum mf_mlt_kind *out);
const char *mf_wire_kernel_name(enum mf_pss_kernel v);
int mf_wire_kernel_parse(const char *name, enum mf_pss_kernel *out);
const char *mf_wire_mis_name(enum mf_mis v);
int mf_wire_mis_parse(const char *name, enum mf_mis *out);
const char *mf_wire_caustics_name(enum mf_caustics v);
int mf_wire_caustics_parse(const char *name, enum mf_caustics *out);
const char *mf_wire_sampler_name(enum mf_sampler_kind v);
int mf_wire_sampler_parse(const char *name, enum mf_sampler_kind *out);
const char *mf_wire_job_state_name(enum mf_wire_job_state v);
int mf_wire_job_state_parse(const char *name, enum mf_wire_job_state *out);
const char *mf_wire_stop_name(enum mf_engine_stop v);
int mf_wire_stop_parse(const char *name, enum mf_engine_stop *out);
const char *mf_wire_stop_message(enum mf_engine_stop v);
/* 1 when name is a state in which a job has ended (done, failed,
 * cancelled); 0 for any other name. */
int mf_wire_job_state_ended(const char *name);
/* 1 when name is the name of state s. */
int mf_wire_job_state_is(const char *name, enum mf_wire_job_state s);

/* The chains' setup into the numbers of rs (files, job and scene are the
 * caller's), and back. Reading, a MIS value the engine does not know is
 * power, and the PSS options the message does not carry are the
 * defaults. */
void mf_wire_setup_to_msg(Metrofarm__V1__RenderSetup *rs, const struct mf_mlt_setup *s);
void mf_wire_setup_from_msg(struct mf_mlt_setup *s, const Metrofarm__V1__RenderSetup *rs);

/* The engine's options as a Submit's JobOptions, at width x height (0:
 * the scene's). MIS other than balance goes as power. */
void mf_wire_options_to_msg(Metrofarm__V1__JobOptions *o, const struct mf_engine_options *e,
                            int width, int height);
/* A Submit's JobOptions into e, defaults first: what is unset (0, or a
 * p_large outside (0, 1], an R-hat limit not above 1) keeps its default,
 * an unknown kernel or MIS name too. MF_EINVAL with the reason in why
 * only for an algorithm the farm does not render; the bounds of each
 * option are the receiver's to check. */
int mf_wire_options_from_msg(struct mf_engine_options *e, const Metrofarm__V1__JobOptions *o,
                             char *why, size_t n);

/* A chain's handed-back state (1.4) and its message. to_msg points m, its
 * streams (an array of MF_STREAM_COUNT the caller provides, with ptrs for
 * the message's list) at s's vectors: m borrows them. from_msg makes s a
 * view of m's vectors (s borrows them: do not close it; copy it with
 * mf_chain_state_copy to keep it) and checks it (mf_chain_state_check):
 * 0, or MF_EPROTO with the reason in why. */
void mf_wire_chain_state_to_msg(Metrofarm__V1__ChainState *m, Metrofarm__V1__PssStream *streams,
                                Metrofarm__V1__PssStream **ptrs, const struct mf_chain_state *s);
int mf_wire_chain_state_from_msg(struct mf_chain_state *s, const Metrofarm__V1__ChainState *m,
                                 char *why, size_t n);

#endif
