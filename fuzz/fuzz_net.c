/* fuzz_net - the network weights loader (core/classifier/netfile.c, the SPNET format of models/README.md)
 * on arbitrary bytes. The checksum is checked last (a mismatch only adds a note to an
 * earlier error), so mutations reach every check before it without help. A net that loads
 * must answer its shape queries; any sanitizer report aborts. */
#include <stdint.h>
#include <stdlib.h>

#include "net.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sp_error err;
    sp_net *net = sp_net_load_mem("fuzz.weights", data, size, &err);
    if (net) {
        if (sp_net_n_inputs(net) < 1 || sp_net_n_layers(net) < 1 || !sp_net_meta(net))
            abort();
        sp_net_destroy(&net);
    }
    return 0;
}
