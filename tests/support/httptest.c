#include "httptest.h"

#include <arpa/inet.h>
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

static int connect_local(int port, double timeout_s)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0)
        return -1;
    struct timeval tv = {(time_t)timeout_s, (suseconds_t)(fmod(timeout_s, 1.0) * 1e6)};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port)};
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (connect(fd, (struct sockaddr *)&a, sizeof(a)) < 0) {
        close(fd);
        return -1;
    }
    return fd;
}

static void split(char *buf, size_t len, struct httptest_response *out)
{
    char *end = strstr(buf, "\r\n\r\n");
    size_t head = end ? (size_t)(end - buf) : len;
    out->headers = malloc(head + 1);
    memcpy(out->headers, buf, head);
    out->headers[head] = '\0';
    size_t off = end ? head + 4 : len;
    out->body_len = len - off;
    out->body = malloc(out->body_len + 1);
    memcpy(out->body, buf + off, out->body_len);
    out->body[out->body_len] = '\0';
    if (sscanf(buf, "HTTP/1.%*d %d", &out->status) != 1)
        out->status = 0;
}

int httptest_raw(int port, const char *request, size_t len, double timeout_s,
                 struct httptest_response *out)
{
    memset(out, 0, sizeof(*out));
    int fd = connect_local(port, timeout_s);
    if (fd < 0)
        return -1;
    for (size_t sent = 0; sent < len;) {
        ssize_t n = send(fd, request + sent, len - sent, MSG_NOSIGNAL);
        if (n <= 0)
            break; /* the server may answer (and close) before it has all */
        sent += (size_t)n;
    }
    size_t cap = 1 << 16, got = 0;
    char *buf = malloc(cap + 1);
    for (;;) {
        if (got == cap) {
            cap *= 2;
            buf = realloc(buf, cap + 1);
        }
        ssize_t n = recv(fd, buf + got, cap - got, 0);
        if (n <= 0) {
            out->closed_by_peer = n == 0 || errno == ECONNRESET;
            break;
        }
        got += (size_t)n;
    }
    buf[got] = '\0';
    close(fd);
    int closed = out->closed_by_peer;
    split(buf, got, out);
    out->closed_by_peer = closed;
    free(buf);
    return 0;
}

int httptest_request(int port, const char *method, const char *path, const char *token,
                     struct httptest_response *out)
{
    char req[1024], auth[400] = "";
    if (token)
        snprintf(auth, sizeof(auth), "Authorization: Bearer %s\r\n", token);
    int n = snprintf(req, sizeof(req),
                     "%s %s HTTP/1.1\r\nHost: 127.0.0.1:%d\r\n%sConnection: close\r\n\r\n", method,
                     path, port, auth);
    return httptest_raw(port, req, (size_t)n, 30.0, out);
}

int httptest_header(const struct httptest_response *r, const char *name, char *out, size_t n)
{
    size_t k = strlen(name);
    for (const char *line = r->headers; line && *line;) {
        const char *eol = strstr(line, "\r\n");
        size_t len = eol ? (size_t)(eol - line) : strlen(line);
        if (len > k && strncasecmp(line, name, k) == 0 && line[k] == ':') {
            const char *v = line + k + 1;
            while (*v == ' ')
                v++;
            snprintf(out, n, "%.*s", (int)(line + len - v), v);
            return 1;
        }
        line = eol ? eol + 2 : NULL;
    }
    return 0;
}

void httptest_free(struct httptest_response *r)
{
    free(r->headers);
    free(r->body);
    memset(r, 0, sizeof(*r));
}

static int name_char(int c, int first)
{
    return isalpha(c) || c == '_' || c == ':' || (!first && isdigit(c));
}

/* name{k="v",...} value: the series and the value, or -1. */
static int parse_sample(const char *line, struct httptest_sample *s)
{
    const char *p = line;
    size_t n = 0;
    while (name_char((unsigned char)p[n], n == 0))
        n++;
    if (n == 0 || n >= sizeof(s->name))
        return -1;
    memcpy(s->name, p, n);
    s->name[n] = '\0';
    p += n;
    if (*p == '{') {
        p++;
        while (*p != '}') {
            size_t k = 0;
            while (name_char((unsigned char)p[k], k == 0))
                k++;
            if (k == 0 || p[k] != '=' || p[k + 1] != '"')
                return -1;
            p += k + 2;
            while (*p && *p != '"')
                p += *p == '\\' && p[1] ? 2 : 1;
            if (*p != '"')
                return -1;
            p++;
            if (*p == ',')
                p++;
            else if (*p != '}')
                return -1;
        }
        p++;
    }
    size_t series = (size_t)(p - line);
    if (series >= sizeof(s->series) || *p != ' ')
        return -1;
    memcpy(s->series, line, series);
    s->series[series] = '\0';
    char *end;
    const char *v = p + 1;
    if (strcmp(v, "+Inf") == 0 || strcmp(v, "-Inf") == 0 || strcmp(v, "NaN") == 0) {
        s->value = v[0] == 'N' ? (double)NAN : v[0] == '+' ? HUGE_VAL : -HUGE_VAL;
        return 0;
    }
    s->value = strtod(v, &end);
    return end != v && *end == '\0' ? 0 : -1;
}

/* The family a sample belongs to: its name, or the histogram's name for
 * its _bucket, _sum and _count. */
static int declared(char (*types)[128], size_t ntypes, const char *name)
{
    for (size_t i = 0; i < ntypes; i++) {
        size_t k = strlen(types[i]);
        if (strncmp(name, types[i], k) == 0 &&
            (name[k] == '\0' || strcmp(name + k, "_bucket") == 0 || strcmp(name + k, "_sum") == 0 ||
             strcmp(name + k, "_count") == 0))
            return 1;
    }
    return 0;
}

int httptest_metrics_parse(const char *text, struct httptest_metrics *m, char *why, size_t n)
{
    memset(m, 0, sizeof(*m));
    char(*types)[128] = calloc(512, sizeof(*types));
    size_t ntypes = 0, cap = 0, lineno = 0;
    double last_bucket = -1;
    char last_family[128] = "";
    int rc = 0;
    for (const char *line = text; *line && rc == 0;) {
        const char *eol = strchr(line, '\n');
        if (eol == NULL) {
            snprintf(why, n, "the text does not end with a newline");
            rc = -1;
            break;
        }
        char buf[1024];
        snprintf(buf, sizeof(buf), "%.*s", (int)(eol - line), line);
        line = eol + 1;
        lineno++;
        char fam[128], type[32];
        if (strncmp(buf, "# TYPE ", 7) == 0) {
            if (sscanf(buf + 7, "%127s %31s", fam, type) != 2 || ntypes == 512 ||
                (strcmp(type, "counter") && strcmp(type, "gauge") && strcmp(type, "histogram") &&
                 strcmp(type, "summary") && strcmp(type, "untyped"))) {
                snprintf(why, n, "line %zu: bad TYPE: %s", lineno, buf);
                rc = -1;
            }
            snprintf(types[ntypes++], sizeof(types[0]), "%s", fam);
            continue;
        }
        if (buf[0] == '#' || buf[0] == '\0')
            continue;
        struct httptest_sample s;
        if (parse_sample(buf, &s) < 0 || !declared(types, ntypes, s.name)) {
            snprintf(why, n, "line %zu: not a sample of a declared family: %s", lineno, buf);
            rc = -1;
            break;
        }
        size_t k = strlen(s.name);
        if (k > 7 && strcmp(s.name + k - 7, "_bucket") == 0) {
            if (strcmp(last_family, s.name) == 0 && s.value < last_bucket) {
                snprintf(why, n, "line %zu: histogram buckets not cumulative: %s", lineno, buf);
                rc = -1;
            }
            snprintf(last_family, sizeof(last_family), "%s", s.name);
            last_bucket = s.value;
        }
        if (m->count == cap) {
            cap = cap ? 2 * cap : 64;
            m->samples = realloc(m->samples, cap * sizeof(*m->samples));
        }
        m->samples[m->count++] = s;
    }
    free(types);
    return rc;
}

double httptest_metric(const struct httptest_metrics *m, const char *series)
{
    for (size_t i = 0; i < m->count; i++)
        if (strcmp(m->samples[i].series, series) == 0)
            return m->samples[i].value;
    return (double)NAN;
}

void httptest_metrics_free(struct httptest_metrics *m)
{
    free(m->samples);
    memset(m, 0, sizeof(*m));
}
