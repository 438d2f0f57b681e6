/* Prints the mean luminance of the demo box at RES x RES and its standard
 * error, path traced in 8 independent batches of SPP samples each, for the
 * deploy tests that are scripts:  refmean RES SPP  ->  "MEAN SE" */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "farmtest.h"

int main(int argc, char **argv)
{
    int res = argc == 3 ? atoi(argv[1]) : 0, spp = argc == 3 ? atoi(argv[2]) : 0;
    if (res < 4 || res > 512 || spp < 8 || spp > 65536) {
        fprintf(stderr, "usage: refmean RES SPP (RES 4..512, SPP 8..65536)\n");
        return 2;
    }
    double mean, se;
    farmtest_reference(res, spp, &mean, &se);
    printf("%.9g %.9g\n", mean, se);
    return 0;
}
