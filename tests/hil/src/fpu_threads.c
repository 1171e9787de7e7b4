/*
 * Guest FPU state per thread: 4 threads each keep their own value in a
 * vector register across sched_yield() and preemption, and check it is still
 * theirs. ymm15 covers the AVX state UML saves itself; zmm31 (AVX-512 only)
 * covers what tests/hil/uml-xstate-shim.c carries. Exit 0 = all intact,
 * 1 = a thread saw another's (or a zeroed) register, 77 = CPU lacks AVX2.
 */
#include <cpuid.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>

#define THREADS 4
#define ITERS 100000

static int bad_ymm[THREADS], bad_zmm[THREADS];
static int has_avx512;
static volatile long last = -1;
static long switches;

static void *run(void *arg)
{
	long id = (long)arg;
	uint64_t v = 0x0101010101010101ull * (uint64_t)(id + 1), out[8];
	for (int it = 0; it < ITERS; it++) {
		/* From memory: vpbroadcastq from a general register is AVX-512 (EVEX) only and
		 * raises SIGILL on an AVX2-only CPU; from m64 it is AVX2. */
		__asm__ volatile("vpbroadcastq %0, %%xmm0\n\tvinserti128 $1, %%xmm0, %%ymm0, %%ymm15"
				 :: "m"(v) : "xmm0", "xmm15");
		if (has_avx512)
			__asm__ volatile("vpbroadcastq %0, %%zmm31" :: "r"(v));
		for (volatile int k = 0; k < 300; k++)
			;
		if (it % 8 == 0)
			sched_yield();
		if (last != id) {
			switches++;
			last = id;
		}
		__asm__ volatile("vmovdqu %%ymm15, %0" : "=m"(out) :: "memory");
		for (int j = 0; j < 4; j++)
			if (out[j] != v) {
				bad_ymm[id]++;
				break;
			}
		if (has_avx512) {
			__asm__ volatile("vmovdqu64 %%zmm31, %0" : "=m"(out) :: "memory");
			for (int j = 0; j < 8; j++)
				if (out[j] != v) {
					bad_zmm[id]++;
					break;
				}
		}
	}
	return 0;
}

int main(void)
{
	unsigned a, b, c, d;
	if (!__get_cpuid_count(7, 0, &a, &b, &c, &d) || !(b & (1u << 5))) {
		printf("SKIP: CPU without AVX2\n");
		return 77;
	}
	has_avx512 = (b >> 16) & 1;
	pthread_t t[THREADS];
	for (long i = 0; i < THREADS; i++)
		pthread_create(&t[i], 0, run, (void *)i);
	int ymm = 0, zmm = 0;
	for (int i = 0; i < THREADS; i++) {
		pthread_join(t[i], 0);
		ymm += bad_ymm[i];
		zmm += bad_zmm[i];
	}
	printf("fpu: %d threads x %d iterations, %ld thread switches seen; "
	       "ymm15 mismatches %d, zmm31 mismatches %d%s\n",
	       THREADS, ITERS, switches, ymm, zmm, has_avx512 ? "" : " (no AVX-512: not tested)");
	if (switches < THREADS * 10) {
		printf("FAIL: threads hardly interleaved; the test proved nothing\n");
		return 1;
	}
	return (ymm || zmm) ? 1 : 0;
}
