#include "label.h"

#include <math.h>
#include <stdlib.h>

void sp_label_by_boxes(const sp_box *boxes, const int *box_labels, int n_boxes,
                       const float *xyz, size_t n, int *out)
{
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        int best = -1;
        float best_solid = INFINITY, best_depth = -INFINITY;
        for (int j = 0; j < n_boxes; j++) {
            float solid = sp_box_solid_distance(&boxes[j], p);
            float depth = solid > 0.0f ? -solid : sp_box_surface_distance(&boxes[j], p);
            if (solid < best_solid || (solid == best_solid && depth > best_depth)) {
                best = j;
                best_solid = solid;
                best_depth = depth;
            }
        }
        out[i] = best >= 0 ? box_labels[best] : -1;
    }
}

double sp_part_iou(const int *pred, const int *truth, size_t n, int n_labels)
{
    if (n_labels <= 0)
        return 1.0;
    double sum = 0.0;
    for (int l = 0; l < n_labels; l++) {
        size_t inter = 0, uni = 0;
        for (size_t i = 0; i < n; i++) {
            if (truth[i] < 0)
                continue;
            int a = pred[i] == l, b = truth[i] == l;
            inter += a && b;
            uni += a || b;
        }
        sum += uni ? (double)inter / (double)uni : 1.0;
    }
    return sum / n_labels;
}
