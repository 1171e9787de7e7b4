/*
 * LD_PRELOAD shim for Debian 12's user-mode-linux (Linux 6.1) on hosts whose
 * XSAVE area is larger than `struct _xstate` (832 bytes), e.g. CPUs with
 * AVX-512 and AMX.
 *
 * Why: UML 6.1 saves and restores a guest task's FPU state with
 * ptrace(PTRACE_{GET,SET}REGSET, NT_X86_XSTATE) using a fixed 832-byte
 * buffer. The host kernel accepts a short buffer for GETREGSET (it
 * truncates) but rejects a SETREGSET whose size is not the full XSAVE size
 * with EFAULT, so the first guest process dies ("userspace - ptrace set fp
 * regs failed, errno = 14", then "Attempted to kill init"). Upstream fixed
 * this later by sizing the buffer from the host (host_fp_size, Linux 6.13+);
 * no Debian 12 package has that, so this shim does the same from outside.
 *
 * How: every XSTATE GETREGSET is done with a full-size buffer; the first
 * 832 bytes go to UML as before and the whole state is kept in a table keyed
 * by UML's buffer address (one buffer per guest task, inside its
 * task_struct). A SETREGSET for that address writes the kept full state
 * with UML's 832 bytes laid over it, so each guest task keeps its own
 * AVX-512 state too. A buffer the table has never seen (a freshly forked
 * task) gets the ptraced process's current state under UML's bytes; the
 * upper registers are caller-saved across the fork() call, so nothing live
 * is lost. If the table is full, the same fallback is used.
 *
 * No allocation through malloc: UML's host process is unusual (its kernel
 * heap wraps malloc), so the table is one anonymous mmap, touched lazily.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/ptrace.h>
#include <sys/syscall.h>
#include <sys/uio.h>
#include <unistd.h>

#ifndef NT_X86_XSTATE
#define NT_X86_XSTATE 0x202
#endif
#ifndef PTRACE_GETREGSET
#define PTRACE_GETREGSET 0x4204
#endif
#ifndef PTRACE_SETREGSET
#define PTRACE_SETREGSET 0x4205
#endif

#define FULL_MAX (64 * 1024) /* larger than any XSAVE area so far (~11 KiB with AMX) */
#define SLOTS 4096

struct slot {
	uintptr_t key; /* UML's buffer address, 0 = free */
	size_t len;    /* bytes of state kept */
};

static struct slot *slots;   /* SLOTS entries */
static unsigned char *blobs; /* SLOTS * FULL_MAX bytes, lazily touched */
static unsigned char scratch[FULL_MAX];
static size_t full_size;     /* host's XSAVE size, learned from the first GET */

static long raw_ptrace(long req, long pid, void *addr, void *data)
{
	return syscall(SYS_ptrace, req, pid, addr, data);
}

static int table_init(void)
{
	if (slots)
		return 0;
	void *s = mmap(NULL, SLOTS * sizeof(struct slot), PROT_READ | PROT_WRITE,
		       MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
	void *b = mmap(NULL, (size_t)SLOTS * FULL_MAX, PROT_READ | PROT_WRITE,
		       MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
	if (s == MAP_FAILED || b == MAP_FAILED)
		return -1;
	slots = s;
	blobs = b;
	return 0;
}

/* Slot for key; create it if `create`. NULL if absent (or table full). */
static struct slot *lookup(uintptr_t key, int create, unsigned char **blob)
{
	if (table_init() != 0)
		return NULL;
	size_t h = (key >> 6) * 2654435761u;
	for (size_t i = 0; i < SLOTS; i++) {
		size_t j = (h + i) % SLOTS;
		if (slots[j].key == key || (create && slots[j].key == 0)) {
			slots[j].key = key;
			*blob = blobs + j * (size_t)FULL_MAX;
			return &slots[j];
		}
		if (slots[j].key == 0)
			return NULL;
	}
	return NULL;
}

static long xstate_get(long pid, struct iovec *iov)
{
	struct iovec big = { scratch, FULL_MAX };
	long r = raw_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &big);
	if (r < 0)
		return r;
	full_size = big.iov_len;
	size_t n = iov->iov_len < big.iov_len ? iov->iov_len : big.iov_len;
	memcpy(iov->iov_base, scratch, n);
	iov->iov_len = n;
	if (big.iov_len > n) {
		unsigned char *blob;
		struct slot *s = lookup((uintptr_t)iov->iov_base, 1, &blob);
		if (s) {
			memcpy(blob, scratch, big.iov_len);
			s->len = big.iov_len;
		}
	}
	return r;
}

static long xstate_set(long pid, struct iovec *iov)
{
	long r = raw_ptrace(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, iov);
	if (r == 0 || errno != EFAULT)
		return r;
	/* Short buffer: build a full one. */
	unsigned char *blob = NULL;
	struct slot *s = lookup((uintptr_t)iov->iov_base, 0, &blob);
	size_t have;
	if (s && s->len > iov->iov_len) {
		memcpy(scratch, blob, s->len);
		have = s->len;
	} else {
		struct iovec cur = { scratch, FULL_MAX };
		if (raw_ptrace(PTRACE_GETREGSET, pid, (void *)NT_X86_XSTATE, &cur) < 0)
			return -1;
		have = cur.iov_len;
	}
	if (have <= iov->iov_len) {
		errno = EFAULT;
		return -1;
	}
	memcpy(scratch, iov->iov_base, iov->iov_len);
	struct iovec full = { scratch, have };
	return raw_ptrace(PTRACE_SETREGSET, pid, (void *)NT_X86_XSTATE, &full);
}

long ptrace(enum __ptrace_request request, ...)
{
	va_list ap;
	va_start(ap, request);
	long pid = va_arg(ap, long);
	void *addr = va_arg(ap, void *);
	void *data = va_arg(ap, void *);
	va_end(ap);

	if ((long)addr == NT_X86_XSTATE && data != NULL) {
		if (request == PTRACE_GETREGSET)
			return xstate_get(pid, data);
		if (request == PTRACE_SETREGSET)
			return xstate_set(pid, data);
	}
	/* glibc's wrapper semantics: PEEK* return the word, errno on failure. */
	if (request == PTRACE_PEEKTEXT || request == PTRACE_PEEKDATA || request == PTRACE_PEEKUSER) {
		long word;
		long r = raw_ptrace(request, pid, addr, &word);
		if (r < 0)
			return -1;
		errno = 0;
		return word;
	}
	return raw_ptrace(request, pid, addr, data);
}
