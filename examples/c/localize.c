/*
 * localize.c: the C ABI end to end. Opens a map, reads the queries that
 * `map-tools export-queries` dumped for it, localizes every one and prints
 * `name qw qx qy qz tx ty tz` for each localized query, in query order: the lines
 * `map-tools localize -o POSES` writes, byte for byte (semloc_format_pose formats the
 * numbers as map-tools does). Summary and errors go to stderr.
 *
 *   localize MAP QUERIES.bin [THREADS] [--odometry ODOMETRY.txt]
 *
 * With --odometry, the queries are one drive's frames in order and a tracker localizes
 * them (semloc_track): the last reported pose, carried by the odometry step to the next
 * frame, is that frame's prior, as `map-tools localize --sequence --odometry` does. The
 * file is the synthetic worlds' odometry.txt, `name_from name_to qw qx qy qz tx ty tz` per
 * line (x_to = R * x_from + t, camera frames); a step counts only from the query just
 * before its target in the dump.
 *
 * Build (see capi/README.md):
 *   cc -std=c11 -Iinclude examples/c/localize.c target/release/libsemloc.a -lpthread -ldl -lm
 */
#include "semloc.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* One query of the dump (format: map-tools/src/cmd/export_queries.rs). */
typedef struct {
    char *name;
    uint32_t camera_model, width, height;
    uint32_t num_params;
    double *params;
    uint32_t num_keypoints;
    float *keypoints;
    uint32_t descriptors_len;
    uint8_t *descriptors;
    uint32_t global_len;
    float *global;
    bool has_candidates;
    uint32_t num_candidates;
    uint32_t *candidates;
    uint32_t label_width, label_height;
    uint8_t *labels;
} dumped_query;

static void fail(semloc_status status, const char *what) {
    char message[1024];
    semloc_last_error(message, sizeof message);
    fprintf(stderr, "error: %s: %s (%s)\n", what, message, semloc_status_name(status));
    exit(1);
}

static void die(const char *what) {
    fprintf(stderr, "error: %s\n", what);
    exit(1);
}

static uint32_t read_u32(FILE *f) {
    unsigned char b[4];
    if (fread(b, 1, 4, f) != 4) die("the query dump is truncated");
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

/* `count` elements of `size` bytes (little-endian, as is the host: checked in main), in a
 * buffer from malloc, aligned for any type. */
static void *read_array(FILE *f, size_t count, size_t size) {
    if (count == 0) return NULL;
    if (count > SIZE_MAX / size) die("the query dump is corrupt");
    void *data = malloc(count * size);
    if (!data) die("out of memory");
    if (fread(data, size, count, f) != count) die("the query dump is truncated");
    return data;
}

static void read_query(FILE *f, dumped_query *q) {
    uint32_t name_len = read_u32(f);
    q->name = malloc((size_t)name_len + 1);
    if (!q->name) die("out of memory");
    if (fread(q->name, 1, name_len, f) != name_len) die("the query dump is truncated");
    q->name[name_len] = '\0';
    q->camera_model = read_u32(f);
    q->width = read_u32(f);
    q->height = read_u32(f);
    q->num_params = read_u32(f);
    q->params = read_array(f, q->num_params, sizeof(double));
    q->num_keypoints = read_u32(f);
    q->keypoints = read_array(f, (size_t)q->num_keypoints * 2, sizeof(float));
    q->descriptors_len = read_u32(f);
    q->descriptors = read_array(f, q->descriptors_len, 1);
    q->global_len = read_u32(f);
    q->global = read_array(f, q->global_len, sizeof(float));
    q->num_candidates = read_u32(f);
    q->has_candidates = q->num_candidates != UINT32_MAX;
    if (!q->has_candidates) q->num_candidates = 0;
    q->candidates = read_array(f, q->num_candidates, sizeof(uint32_t));
    q->label_width = read_u32(f);
    q->label_height = read_u32(f);
    q->labels = read_array(f, (size_t)q->label_width * q->label_height, 1);
}

/* The odometry file's steps. */
typedef struct {
    char from[1024], to[1024];
    semloc_pose motion;
} odometry_step;

static odometry_step *read_odometry(const char *path, size_t *count) {
    FILE *f = fopen(path, "r");
    if (!f) die("cannot open the odometry file");
    odometry_step *steps = NULL;
    size_t n = 0, capacity = 0;
    char line[4096];
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#' || line[strspn(line, " \t\r\n")] == '\0') continue;
        if (n == capacity) {
            capacity = capacity ? 2 * capacity : 64;
            steps = realloc(steps, capacity * sizeof *steps);
            if (!steps) die("out of memory");
        }
        odometry_step *s = &steps[n];
        double *q = s->motion.quat_wxyz, *t = s->motion.translation;
        if (sscanf(line, "%1023s %1023s %lf %lf %lf %lf %lf %lf %lf", s->from, s->to, &q[0], &q[1], &q[2], &q[3],
                   &t[0], &t[1], &t[2]) != 9)
            die("a line of the odometry file is not `name_from name_to qw qx qy qz tx ty tz`");
        n++;
    }
    fclose(f);
    *count = n;
    return steps;
}

/* The step to `name` from `previous` (NULL: the first frame), or NULL. */
static const semloc_pose *odometry_to(const odometry_step *steps, size_t count, const char *name,
                                      const char *previous) {
    for (size_t i = 0; previous && i < count; i++) {
        if (strcmp(steps[i].to, name) == 0) return strcmp(steps[i].from, previous) == 0 ? &steps[i].motion : NULL;
    }
    return NULL;
}

static void free_query(dumped_query *q) {
    free(q->name);
    free(q->params);
    free(q->keypoints);
    free(q->descriptors);
    free(q->global);
    free(q->candidates);
    free(q->labels);
}

int main(int argc, char **argv) {
    const char *positional[3] = {NULL, NULL, NULL};
    const char *odometry_path = NULL;
    int num_positional = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--odometry") == 0 && i + 1 < argc) {
            odometry_path = argv[++i];
        } else if (num_positional < 3) {
            positional[num_positional++] = argv[i];
        } else {
            num_positional = 0;
            break;
        }
    }
    if (num_positional < 2) {
        fprintf(stderr, "usage: %s MAP QUERIES.bin [THREADS] [--odometry ODOMETRY.txt]\n", argv[0]);
        return 2;
    }
    if (!semloc_abi_compatible()) {
        fprintf(stderr, "error: libsemloc %s implements ABI %u, this program was built for ABI %u\n",
                semloc_version(), (unsigned)semloc_abi_version(), (unsigned)SEMLOC_ABI_VERSION);
        return 1;
    }
    const uint16_t probe = 1;
    if (*(const unsigned char *)&probe != 1) die("the query dump is little-endian; this host is not");

    /* 1. The map, verified (as map-tools localize does). */
    semloc_map *map = NULL;
    semloc_status status = semloc_map_open(positional[0], SEMLOC_MAP_VERIFY, &map);
    if (status != SEMLOC_OK) fail(status, "opening the map");
    semloc_map_info info;
    status = semloc_map_get_info(map, &info);
    if (status != SEMLOC_OK) fail(status, "semloc_map_get_info");

    /* 2. A localizer with the defaults (those of map-tools localize), or a tracker over one. */
    semloc_config config;
    status = semloc_config_default(&config);
    if (status != SEMLOC_OK) fail(status, "semloc_config_default");
    if (positional[2]) config.threads = (uint32_t)strtoul(positional[2], NULL, 10);
    semloc_localizer *localizer = NULL;
    semloc_tracker *tracker = NULL;
    odometry_step *steps = NULL;
    size_t num_steps = 0;
    if (odometry_path) {
        steps = read_odometry(odometry_path, &num_steps);
        semloc_tracker_options options = semloc_tracker_options_default();
        status = semloc_tracker_new(map, &config, &options, &tracker);
        if (status != SEMLOC_OK) fail(status, "building the tracker");
    } else {
        status = semloc_localizer_new(map, &config, &localizer);
        if (status != SEMLOC_OK) fail(status, "building the localizer");
    }
    /* The localizer (or tracker) holds its own reference to the map. */
    semloc_map_free(map);

    FILE *dump = fopen(positional[1], "rb");
    if (!dump) die("cannot open the query dump");
    char magic[8];
    if (fread(magic, 1, 8, dump) != 8 || memcmp(magic, "SEMLOCQ1", 8) != 0) die("not a query dump (SEMLOCQ1)");
    uint32_t count = read_u32(dump);
    uint32_t kind = read_u32(dump), dim = read_u32(dump);
    if (kind != info.descriptor_kind || dim != info.descriptor_dim) die("the dump was exported for another map");

    /* 3. Localize every query. */
    semloc_candidate candidates[8];
    uint32_t localized = 0;
    char *previous = NULL; /* the name of the query before this one */
    for (uint32_t i = 0; i < count; i++) {
        dumped_query d;
        read_query(dump, &d);
        semloc_query q = {
            .camera_model = d.camera_model,
            .width = d.width,
            .height = d.height,
            .camera_params = d.params,
            .num_camera_params = d.num_params,
            .keypoints = d.keypoints,
            .num_keypoints = d.num_keypoints,
            .descriptors = d.descriptors,
            .descriptors_len = d.descriptors_len,
            .global = d.global,
            .global_len = d.global_len,
            .candidates = d.candidates,
            .num_candidates = d.num_candidates,
            .labels = d.labels,
            .labels_len = (size_t)d.label_width * d.label_height,
            .label_width = d.label_width,
            .label_height = d.label_height,
            .label_stride = d.label_width,
            .prior = NULL,
        };
        /* Candidates given but none listed (a pairs file without this query): an empty,
         * not an absent, list. */
        static const uint32_t no_candidates[1] = {0};
        if (d.has_candidates && d.num_candidates == 0) q.candidates = no_candidates;
        semloc_result result = {.candidates = candidates, .candidates_capacity = 8};
        if (tracker) {
            const semloc_pose *step = odometry_to(steps, num_steps, d.name, previous);
            status = semloc_track(tracker, &q, step, &result, NULL);
        } else {
            status = semloc_localize(localizer, &q, &result);
        }
        if (status != SEMLOC_OK) {
            char message[1024];
            semloc_last_error(message, sizeof message);
            fprintf(stderr, "%s: %s (%s)\n", d.name, message, semloc_status_name(status));
        } else if (result.outcome == SEMLOC_LOCALIZED) {
            char text[SEMLOC_POSE_TEXT_MAX];
            status = semloc_format_pose(&result.pose, text, sizeof text, NULL);
            if (status != SEMLOC_OK) fail(status, "semloc_format_pose");
            printf("%s %s\n", d.name, text);
            localized++;
        }
        free(previous);
        previous = d.name;
        d.name = NULL;
        free_query(&d);
    }
    fclose(dump);
    free(previous);
    free(steps);
    semloc_localizer_free(localizer);
    semloc_tracker_free(tracker);
    fprintf(stderr, "localized %u/%u queries (libsemloc %s)\n", (unsigned)localized, (unsigned)count, semloc_version());
    return 0;
}
