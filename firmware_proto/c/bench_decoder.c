/* Decoder throughput: bench_decoder FILE [SECONDS] decodes FILE repeatedly for about SECONDS
 * (default 1) and prints {"c_decode_mb_s": ..., "c_decode_frames_s": ..., "frames": ...}. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "dani_proto.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    FILE *f;
    unsigned char *data;
    long size;
    double budget = argc > 2 ? atof(argv[2]) : 1.0;
    double start;
    double elapsed;
    unsigned long long bytes = 0;
    unsigned long long frames = 0;
    unsigned long sink = 0;
    dani_decoder_t dec;
    dani_frame_t frame;
    if (argc < 2 || (f = fopen(argv[1], "rb")) == NULL) {
        fprintf(stderr, "bench_decoder: error: usage: bench_decoder FILE [SECONDS]\n");
        return 2;
    }
    fseek(f, 0, SEEK_END);
    size = ftell(f);
    fseek(f, 0, SEEK_SET);
    data = malloc((size_t)size + 1);
    if (data == NULL || fread(data, 1, (size_t)size, f) != (size_t)size) {
        fprintf(stderr, "bench_decoder: error: cannot read %s\n", argv[1]);
        return 1;
    }
    fclose(f);
    dani_decoder_init(&dec);
    start = now_s();
    do {
        long i;
        for (i = 0; i < size; i++) {
            if (dani_decoder_push(&dec, data[i], &frame) == DANI_RX_FRAME) {
                frames++;
                sink += frame.payload[0];
            }
        }
        bytes += (unsigned long long)size;
        elapsed = now_s() - start;
    } while (elapsed < budget);
    printf("{\"c_decode_mb_s\": %.2f, \"c_decode_frames_s\": %.0f, \"frames\": %llu, \"sink\": %lu}\n",
           (double)bytes / elapsed / 1e6, (double)frames / elapsed, frames, sink % 2);
    free(data);
    return 0;
}
