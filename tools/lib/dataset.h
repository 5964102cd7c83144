/* dataset.h - the training set of the cluster classifier: distance fields of virtual
 * partial scans of the collection, each with its shape, its class (the shape's cluster)
 * and its side of the train/test split (by shape: every scan of a shape on one side).
 *
 * File layout (little-endian; written by tools/makescans, read by tools/train and the
 * evaluators; build output, not a model, so it is not versioned in models/):
 *   8 bytes magic "SPDS\r\n\032\n", u32 version (1), u32 R (grid side), u32 N (samples),
 *   u32 K (classes), u64 seed; then N records: u32 shape, u32 scan, u32 class, u8 split
 *   (0 train, 1 test), then R^3 int8: round(127 * channel 0 of sp_field_build), whose sign
 *   carries channel 1 (known where >= 0, unknown where < 0; see core/classifier/field.h).
 *
 * Owns: sp_dataset and its buffers. */
#ifndef SP_DATASET_H
#define SP_DATASET_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "geometry.h"
#include "scan.h"

#define SP_DATASET_VERSION 1
#define SP_DATASET_CHANNELS 2 /* the network input: distance and known mask */

typedef struct {
    int resolution, n, n_classes;
    uint64_t seed;
    uint32_t *shape, *scan, *label; /* n each */
    uint8_t *split;                 /* n */
    int8_t *field;                  /* n * R^3 */
} sp_dataset;

void sp_dataset_init(sp_dataset *d);
void sp_dataset_clear(sp_dataset *d);
int sp_dataset_alloc(sp_dataset *d, int resolution, int n, int n_classes, uint64_t seed,
                     sp_error *err);
int sp_dataset_write(const sp_dataset *d, const char *path, sp_error *err);
int sp_dataset_read(const char *path, sp_dataset *d, sp_error *err);

/* Quantises a 2-channel field (core/classifier/field.h layout) into sample i. */
void sp_dataset_put_field(sp_dataset *d, int i, const float *field);

/* Expands sample i into the network's 2-channel input (2 * R^3 floats). */
void sp_dataset_get_input(const sp_dataset *d, int i, float *input);

/* The same expansion for any quantised field of R^3 values. */
void sp_dataset_expand(const int8_t *q, int resolution, float *input);

/* The scanner settings for making training and evaluation scans of a mesh with the given
 * bounds: the training resolution, and depth noise as a sensor would give on the object
 * scaled down to at most SP_DATASET_SCANNED_DIAG metres (and the points scaled back up):
 * the sensor noise grows with the square of the depth, and a 40 m airliner seen from
 * 100 m would otherwise be metres of noise, which no depth camera is used for. */
#define SP_DATASET_SCANNED_DIAG 2.0f
void sp_dataset_scan_options(const sp_bounds *object, sp_scan_options *so);

/* The train/test side of a shape: 1 (test) for about a fifth of shapes, by a hash of its
 * id, so the split never depends on the order or the number of shapes. */
int sp_dataset_split_of(const char *shape_id);
#define SP_DATASET_SPLIT_RULE "held out when (fnv1a64(id) >> 33) % 5 == 0 " \
                              "(tools/lib/dataset.c sp_dataset_split_of)"

/* The half of the held-out shapes a shape falls in for choices made on held-out data
 * (models/labels.json): 0 validation (choose there), 1 test (report there); by another bit
 * of the same hash, so about half of each. */
int sp_dataset_eval_half(const char *shape_id);

#endif
