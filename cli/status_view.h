/* How the client commands show a job's status and the farm's replies: a
 * table row, a block of lines (redrawn in place by watch), or one JSON
 * line. Output only; the messages are borrowed. */
#ifndef MF_CLI_STATUS_VIEW_H
#define MF_CLI_STATUS_VIEW_H

#include <jansson.h>

#include "net/frame.h"

/* The status as a JSON object (new reference). */
json_t *mf_status_view_json(const Metrofarm__V1__JobStatus *s);
/* Prints o compactly on one line and flushes; takes the reference. */
void mf_status_view_print_json(json_t *o);
/* One row of the status table (its header: mf_status_view_header). */
void mf_status_view_header(void);
void mf_status_view_row(const Metrofarm__V1__JobStatus *s);
/* One status block, each line clipped to the terminal; with_groups adds
 * the per-group table. Returns the number of lines written. */
int mf_status_view_draw(const Metrofarm__V1__JobStatus *s, int with_groups);
/* The workers table and the coordinator's refusal counters, or each
 * worker and then the counters as one JSON line each. */
void mf_status_view_workers(const Metrofarm__V1__WorkerList *l, int json);

#endif
