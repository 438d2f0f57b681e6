/* A small HTTP/1.1 client for tests, over a plain socket to 127.0.0.1,
 * and a parser of Prometheus's text exposition format (0.0.4) that checks
 * the grammar as it reads. Every read is bounded by a receive timeout. */
#ifndef MF_TESTS_HTTPTEST_H
#define MF_TESTS_HTTPTEST_H

#include <stddef.h>

struct httptest_response {
    int status;    /* 0: no status line came back */
    char *headers; /* the header block, NUL-terminated */
    char *body;    /* body_len bytes and a NUL */
    size_t body_len;
    int closed_by_peer; /* the read ended on the server's close, not a timeout */
};

/* Sends the raw request bytes (the whole request) to 127.0.0.1:port and
 * reads the answer until the server closes the connection or timeout_s
 * seconds pass without a byte. Returns 0, or -1 when it cannot connect. */
int httptest_raw(int port, const char *request, size_t len, double timeout_s,
                 struct httptest_response *out);
/* A request with "Connection: close"; token (may be NULL) goes in an
 * Authorization: Bearer header. */
int httptest_request(int port, const char *method, const char *path, const char *token,
                     struct httptest_response *out);
/* The value of header name (case-insensitive) copied into out; 0 if
 * absent. */
int httptest_header(const struct httptest_response *r, const char *name, char *out, size_t n);
void httptest_free(struct httptest_response *r);

/* The samples of a metrics text. */
struct httptest_sample {
    char series[256]; /* the name and its labels as written: name{k="v",...} */
    char name[128];
    double value;
};
struct httptest_metrics {
    struct httptest_sample *samples;
    size_t count;
};
/* Parses text. Returns 0, or -1 with a reason in why (its line) when a
 * line breaks the format: a sample before its family's TYPE, a bad name,
 * label or value, or a histogram whose buckets are not cumulative. */
int httptest_metrics_parse(const char *text, struct httptest_metrics *m, char *why, size_t n);
/* The value of series (exactly as written, e.g. a{b="c"}); NAN if none. */
double httptest_metric(const struct httptest_metrics *m, const char *series);
void httptest_metrics_free(struct httptest_metrics *m);

#endif
