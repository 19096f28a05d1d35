/*
 * flowplan._gridsearch: the grid A* search and the flow layer's disk inflation, in C.
 *
 * A small CPython extension built by setuptools from this one file (setup.py,
 * ext_modules); it uses only the C API and the buffer protocol (no numpy
 * headers), so it compiles with the system C compiler and nothing else. Python callers:
 * flowplan/_kernels.py (the loader and the thin wrappers) and flowplan/planners/astar.py.
 * Why C rather than numba: docs/flowplan.md, "Why a C extension".
 *
 *   Workspace(ec, rows, cols, resolution, hscale, mdi, mdj)
 *       The per-costmap state of the search: a reference to the edge costs ``ec`` (float64,
 *       rows*cols*8, C-contiguous, read-only here) and the per-cell arrays (generation stamp,
 *       g, h, parent) and heap, allocated once and reused by every query: a cell's entries
 *       count only where its stamp is this query's, so no query initialises the whole map.
 *   Workspace.search(s, t, fwd, back, nactive) -> (cost, expanded, path)
 *       A* from flat cell s to t; ``path`` a bytearray of int64 (i, j) pairs, start -> goal
 *       (empty and cost = inf when t is unreachable). fwd/back: the ALT landmark tables
 *       (L, n) float64 C-contiguous (L = 0 for none). The GIL is released while searching.
 *   inflate_disk(strength, radius2, n, out)
 *       For each cell, the flat index of the strongest cell within the disk (into ``out``).
 *
 * The arithmetic is the reference's, operation for operation (tests compare costs to 1e-9
 * against networkx and the scipy reference); -ffp-contract=off keeps the compiler from fusing
 * multiply-adds, which would change the last bits of h and of the quantised heap keys.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define SQRT2_M1 0.41421356237309515 /* math.sqrt(2.0) - 1.0, as the Python reference has it */
#define MAX_ACTIVE 16
#define NBUCKETS 65

/* An open-list entry: the key is f = g + h in units of 1e-13 h(s) (see run_search). */
typedef struct {
    uint64_t key;
    double g;
    int64_t v;
} Entry;

/* The open list is a radix heap (Ahuja, Mehlhorn, Orlin & Tarjan 1990) on the integer keys:
 * A* with a consistent heuristic pops keys in nondecreasing order, which is all a radix heap
 * needs. Bucket k >= 1 holds the entries whose key first differs from ``last`` (the key popped
 * last) in bit k - 1; bucket 0 those equal to ``last``, kept sorted by g so that ties go to
 * the larger g, as they did in the binary heap this replaced (see tie_push). An entry moves
 * down at most 64 buckets in its life. Measured on the warehouse's corner-to-corner query
 * (478,735 cells settled): the binary heap's sift-downs were 2/3 of all instructions
 * (callgrind); this open list took the query from ~145 to ~70 ms. */
typedef struct {
    Entry *e;
    Py_ssize_t size, cap;
} Bucket;

/* One cell's search state but its stamp. The stamp is apart, in a dense int32 array: most
 * neighbour visits only read it (closed cells), and the dense array measured faster than
 * the stamp inside this struct or four separate arrays. */
typedef struct {
    int32_t parent; /* flat index of the cell it was reached from (-1: the start) */
    double g;       /* cost from the start [m] */
    double h;       /* heuristic to the goal [m] */
} Cell;

typedef struct {
    PyObject_HEAD
    Py_buffer ec; /* float64 (n * 8): edge costs, slot k = the move (mdi[k], mdj[k]) */
    int have_ec;
    Py_ssize_t n, rows, cols;
    double r, hscale;
    int64_t offs[8];
    int64_t mdi[8], mdj[8];
    Cell *cell;
    int32_t *stamp;
    int64_t gen;
    Bucket bucket[NBUCKETS];
    uint64_t mask; /* bit k set: bucket k (k >= 1) is not empty */
    uint64_t last; /* the key popped last (the radix heap's reference) */
    int busy;      /* a search is running (the GIL is released meanwhile) */
} Workspace;

/* The heuristic of cell v = (i, j) toward t = (ti, tj): octile distance [m] times the smallest
 * multiplier, raised by the active landmarks' ALT bounds. */
static inline double heuristic(int64_t i, int64_t j, int64_t v, int64_t t, int64_t ti,
                               int64_t tj, double r, double hscale, const double *fwd,
                               const double *back, Py_ssize_t n, const int64_t *active, int na)
{
    int64_t a = i > ti ? i - ti : ti - i;
    int64_t b = j > tj ? j - tj : tj - j;
    int64_t mx = a > b ? a : b, mn = a > b ? b : a;
    double hv = r * ((double)mx + SQRT2_M1 * (double)mn) * hscale;
    for (int q = 0; q < na; q++) {
        const double *f = fwd + active[q] * n, *bk = back + active[q] * n;
        double v1 = f[t] - f[v];
        double v2 = bk[v] - bk[t];
        if (v1 > hv) hv = v1;
        if (v2 > hv) hv = v2;
    }
    return hv;
}

static int bucket_append(Bucket *b, Entry e)
{
    if (b->size == b->cap) {
        Py_ssize_t cap = b->cap ? 2 * b->cap : 256;
        Entry *ne = realloc(b->e, (size_t)cap * sizeof(Entry));
        if (ne == NULL) return -1;
        b->e = ne;
        b->cap = cap;
    }
    b->e[b->size++] = e;
    return 0;
}

/* Bucket 0, the entries whose key equals ``last``, is kept sorted by g (ascending; the top,
 * popped next, has the largest g). Pushes into it are nearly always a child of the cell just
 * popped: its key equals the parent's, so its g is larger than every g in the bucket and it
 * goes on top after at most its siblings (insertion from the top). A bucket refilled from a
 * higher one arrives unsorted and is sorted once (tie_sort). */
static int tie_push(Bucket *b, Entry e)
{
    if (bucket_append(b, e) < 0) return -1;
    Entry *h = b->e;
    Py_ssize_t i = b->size - 1;
    while (i > 0 && h[i - 1].g > e.g) {
        h[i] = h[i - 1];
        i--;
    }
    h[i] = e;
    return 0;
}

/* Sort e[0..n) by g, ascending: quicksort (median of three, the smaller side first, so the
 * stack stays O(log n)) finished by insertion sort. Inline comparisons on g: glibc's qsort,
 * with its comparison callback and byte-wise element copies, took 60 % of the warehouse's
 * corner query. */
static void sort_by_g(Entry *e, Py_ssize_t n)
{
    Py_ssize_t lo_st[64], hi_st[64];
    int top = 0;
    Py_ssize_t lo = 0, hi = n - 1;
    for (;;) {
        while (hi - lo > 16) {
            Py_ssize_t mid = lo + (hi - lo) / 2;
            Entry t;
            if (e[mid].g < e[lo].g) { t = e[mid]; e[mid] = e[lo]; e[lo] = t; }
            if (e[hi].g < e[lo].g) { t = e[hi]; e[hi] = e[lo]; e[lo] = t; }
            if (e[hi].g < e[mid].g) { t = e[hi]; e[hi] = e[mid]; e[mid] = t; }
            const double pivot = e[mid].g;
            Py_ssize_t i = lo, j = hi;
            while (i <= j) {
                while (e[i].g < pivot) i++;
                while (e[j].g > pivot) j--;
                if (i <= j) {
                    t = e[i];
                    e[i] = e[j];
                    e[j] = t;
                    i++;
                    j--;
                }
            }
            /* [lo, j] and [i, hi] remain: push the larger, go on with the smaller */
            if (j - lo < hi - i) {
                lo_st[top] = i;
                hi_st[top++] = hi;
                hi = j;
            } else {
                lo_st[top] = lo;
                hi_st[top++] = j;
                lo = i;
            }
        }
        if (top == 0) break;
        top--;
        lo = lo_st[top];
        hi = hi_st[top];
    }
    for (Py_ssize_t i = 1; i < n; i++) {
        const Entry x = e[i];
        Py_ssize_t j = i;
        while (j > 0 && e[j - 1].g > x.g) {
            e[j] = e[j - 1];
            j--;
        }
        e[j] = x;
    }
}

static void tie_sort(Bucket *b)
{
    if (b->size > 1) sort_by_g(b->e, b->size);
}

static inline Entry tie_pop(Bucket *b)
{
    return b->e[--b->size];
}

static inline int bucket_of(uint64_t key, uint64_t last)
{
    return key == last ? 0 : 64 - __builtin_clzll(key ^ last);
}

/* Push e; a key below ``last`` (rounding of a consistent heuristic: at most a unit or two)
 * is raised to it. Returns -1 when out of memory. */
static inline int open_push(Workspace *w, Entry e)
{
    if (e.key < w->last) e.key = w->last;
    int k = bucket_of(e.key, w->last);
    if (k == 0) return tie_push(&w->bucket[0], e);
    w->mask |= (uint64_t)1 << (k - 1);
    return bucket_append(&w->bucket[k], e);
}

/* Pop the smallest key (ties: the larger g) into *out. Returns 1, 0 when empty, -1 when out
 * of memory. */
static inline int open_pop(Workspace *w, Entry *out)
{
    Bucket *b0 = &w->bucket[0];
    if (b0->size == 0) {
        if (w->mask == 0) return 0;
        int k = __builtin_ctzll(w->mask) + 1;
        Bucket *bk = &w->bucket[k];
        uint64_t m = bk->e[0].key;
        for (Py_ssize_t q = 1; q < bk->size; q++)
            if (bk->e[q].key < m) m = bk->e[q].key;
        w->last = m;
        w->mask &= ~((uint64_t)1 << (k - 1));
        Py_ssize_t size = bk->size;
        bk->size = 0; /* its entries all go to lower buckets */
        for (Py_ssize_t q = 0; q < size; q++) {
            const Entry e = bk->e[q];
            int j = bucket_of(e.key, m);
            if (j == 0) {
                if (bucket_append(b0, e) < 0) return -1;
            } else {
                w->mask |= (uint64_t)1 << (j - 1);
                if (bucket_append(&w->bucket[j], e) < 0) return -1;
            }
        }
        tie_sort(b0);
    }
    *out = tie_pop(b0);
    return 1;
}

/* Quantised key of f: an integer below 2^64 (clamped; f / h(s) would have to exceed 1.8e6). */
static inline uint64_t key_of(double fq)
{
    return fq < 1.8e19 ? (uint64_t)fq : (uint64_t)18000000000000000000ull;
}

static void Workspace_dealloc(Workspace *self)
{
    if (self->have_ec) PyBuffer_Release(&self->ec);
    free(self->cell);
    free(self->stamp);
    for (int k = 0; k < NBUCKETS; k++) free(self->bucket[k].e);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int read_moves(PyObject *seq, int64_t out[8], const char *name)
{
    PyObject *fast = PySequence_Fast(seq, name);
    if (fast == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(fast) != 8) {
        PyErr_Format(PyExc_ValueError, "%s must hold 8 moves, got %zd", name,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (int k = 0; k < 8; k++) {
        long long x = PyLong_AsLongLong(PySequence_Fast_GET_ITEM(fast, k));
        if (x == -1 && PyErr_Occurred()) {
            Py_DECREF(fast);
            return -1;
        }
        if (x < -1 || x > 1) {
            PyErr_Format(PyExc_ValueError, "%s[%d] = %lld is not a unit step", name, k, x);
            Py_DECREF(fast);
            return -1;
        }
        out[k] = (int64_t)x;
    }
    Py_DECREF(fast);
    return 0;
}

static int Workspace_init(Workspace *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"ec", "rows", "cols", "resolution", "hscale", "mdi", "mdj", NULL};
    PyObject *ec, *mdi, *mdj;
    Py_ssize_t rows, cols;
    double r, hscale;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OnnddOO", kwlist, &ec, &rows, &cols, &r,
                                     &hscale, &mdi, &mdj))
        return -1;
    if (self->have_ec) {
        PyErr_SetString(PyExc_RuntimeError, "Workspace is initialised once");
        return -1;
    }
    if (rows <= 0 || cols <= 0 || rows > INT32_MAX / cols) {
        PyErr_Format(PyExc_ValueError, "grid %zd x %zd is empty or above 2^31 cells", rows,
                     cols);
        return -1;
    }
    if (read_moves(mdi, self->mdi, "mdi") < 0 || read_moves(mdj, self->mdj, "mdj") < 0)
        return -1;
    if (PyObject_GetBuffer(ec, &self->ec, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    self->have_ec = 1;
    Py_ssize_t n = rows * cols;
    if (strcmp(self->ec.format, "d") != 0 || self->ec.itemsize != 8 ||
        self->ec.len != n * 8 * 8) {
        PyErr_Format(PyExc_ValueError,
                     "edge costs must be float64 with %zd entries (rows*cols*8), got format "
                     "'%s' and %zd bytes", n * 8, self->ec.format, self->ec.len);
        return -1;
    }
    /* A finite cost on a move that leaves the grid (or wraps into the next row) would send
     * the search out of its arrays: the border cells' slots are checked once here. */
    const double *ecb = (const double *)self->ec.buf;
    for (Py_ssize_t i = 0; i < rows; i++) {
        const int edge_row = i == 0 || i == rows - 1;
        for (Py_ssize_t j = 0; j < cols; j += (edge_row || j == cols - 1) ? 1 : cols - 1) {
            for (int k = 0; k < 8; k++) {
                const Py_ssize_t vi = i + self->mdi[k], vj = j + self->mdj[k];
                if ((vi < 0 || vi >= rows || vj < 0 || vj >= cols) &&
                    ecb[(i * cols + j) * 8 + k] != INFINITY) {
                    PyErr_Format(PyExc_ValueError,
                                 "edge cost of the move (%lld, %lld) from cell (%zd, %zd) "
                                 "leaves the grid but is not inf",
                                 (long long)self->mdi[k], (long long)self->mdj[k], i, j);
                    return -1;
                }
            }
        }
    }
    self->n = n;
    self->rows = rows;
    self->cols = cols;
    self->r = r;
    self->hscale = hscale;
    for (int k = 0; k < 8; k++) self->offs[k] = self->mdi[k] * cols + self->mdj[k];
    self->cell = calloc((size_t)n, sizeof(Cell));
    self->stamp = calloc((size_t)n, sizeof(int32_t));
    self->gen = 0;
    if (!self->cell || !self->stamp) {
        PyErr_NoMemory();
        return -1;
    }
    return 0;
}

/* A landmark table argument: (L, n) float64 C-contiguous, or any array with L = 0. */
static int get_table(PyObject *obj, Py_buffer *view, Py_ssize_t n, Py_ssize_t *nl,
                     const char *name)
{
    if (PyObject_GetBuffer(obj, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0)
        return -1;
    if (strcmp(view->format, "d") != 0 || view->ndim != 2) {
        PyErr_Format(PyExc_ValueError, "%s must be a 2-d float64 array", name);
        PyBuffer_Release(view);
        return -1;
    }
    *nl = view->shape[0];
    if (*nl > 0 && view->shape[1] != n) {
        PyErr_Format(PyExc_ValueError, "%s has %zd columns, the grid %zd cells", name,
                     view->shape[1], n);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* The search proper, without the GIL. Returns 1 = goal popped, 0 = exhausted, -1 = no memory. */
static int run_search(Workspace *w, int64_t s, int64_t t, const double *fwd, const double *back,
                      Py_ssize_t nl, Py_ssize_t nactive, int64_t *expanded_out)
{
    const Py_ssize_t n = w->n;
    const int64_t cols = w->cols;
    const double r = w->r, hscale = w->hscale;
    const double *ec = (const double *)w->ec.buf;
    Cell *cell = w->cell;
    int32_t *stamp = w->stamp;

    w->gen += 1;
    if (2 * w->gen + 1 >= INT32_MAX) { /* stamps exhausted: one full reset per 1e9 queries */
        for (Py_ssize_t q = 0; q < n; q++) stamp[q] = 0;
        w->gen = 1;
    }
    const int32_t seen = (int32_t)(2 * w->gen), done = seen + 1;
    const int64_t ti = t / cols, tj = t - ti * cols;

    /* ALT: of the landmarks whose tables reach t, the nactive with the best bound at s (ties:
     * the lower index), chosen by insertion. */
    int64_t active[MAX_ACTIVE];
    double best[MAX_ACTIVE];
    int na = 0;
    if (nactive > MAX_ACTIVE) nactive = MAX_ACTIVE;
    for (Py_ssize_t k = 0; k < nl && nactive > 0; k++) {
        const double *f = fwd + k * n, *bk = back + k * n;
        if (!(isfinite(f[t]) && isfinite(bk[t]))) continue;
        double a = f[t] - f[s], b = bk[s] - bk[t];
        double bkv = a > b ? a : b;
        int pos = na;
        while (pos > 0 && best[pos - 1] < bkv) pos--;
        if (pos >= nactive) continue;
        int last = na < nactive ? na : (int)nactive - 1;
        for (int q = last; q > pos; q--) {
            best[q] = best[q - 1];
            active[q] = active[q - 1];
        }
        best[pos] = bkv;
        active[pos] = k;
        if (na < nactive) na++;
    }

    const int64_t si = s / cols;
    const double hs = heuristic(si, s - si * cols, s, t, ti, tj, r, hscale, fwd, back, n, active,
                                na);
    /* Keys are f in units of 1e-13 h(s): rounding noise (~1e-16 f per move) no longer splits
     * ties, so the larger-g rule decides them. Closed cells are not reopened, so a path of L
     * moves can come out at most ~L units (5e-10 relative at L = 5000) above the optimum. */
    const double invq = hs > 0.0 ? 1e13 / hs : 1e13;
    stamp[s] = seen;
    cell[s].g = 0.0;
    cell[s].h = hs;
    cell[s].parent = -1;
    for (int k = 0; k < NBUCKETS; k++) w->bucket[k].size = 0;
    w->mask = 0;
    const Entry e0 = {key_of(floor(hs * invq + 0.5)), 0.0, s};
    w->last = e0.key;
    if (tie_push(&w->bucket[0], e0) < 0) return -1;
    int64_t expanded = 0;
    int state = 0;
    for (;;) {
        Entry top;
        const int got = open_pop(w, &top);
        if (got <= 0) {
            state = got; /* 0: exhausted, -1: out of memory */
            break;
        }
        const int64_t u = top.v;
        const double gu_e = top.g;
        Cell *cu = &cell[u];
        if (stamp[u] == done || gu_e > cu->g) continue; /* stale entry (lazy deletion) */
        stamp[u] = done;
        expanded++;
        if (u == t) {
            state = 1;
            break;
        }
        const double gu = cu->g;
        const double *eu = ec + u * 8;
        const int64_t ui = u / cols, uj = u - ui * cols;
        for (int k8 = 0; k8 < 8; k8++) {
            const double c_uv = eu[k8];
            if (c_uv == INFINITY) continue;
            const int64_t v = u + w->offs[k8];
            const double ng = gu + c_uv;
            const int32_t sv = stamp[v];
            Cell *cv = &cell[v];
            if (sv == done) continue; /* consistent heuristic: a closed cell's g is final */
            double hv;
            if (sv == seen) {
                if (ng >= cv->g) continue;
                hv = cv->h;
            } else {
                hv = heuristic(ui + w->mdi[k8], uj + w->mdj[k8], v, t, ti, tj, r, hscale, fwd,
                               back, n, active, na);
                cv->h = hv;
            }
            stamp[v] = seen;
            cv->g = ng;
            cv->parent = (int32_t)u;
            const Entry e = {key_of(floor((ng + hv) * invq + 0.5)), ng, v};
            if (open_push(w, e) < 0) {
                *expanded_out = expanded;
                return -1;
            }
        }
    }
    *expanded_out = expanded;
    return state;
}

static PyObject *Workspace_search(Workspace *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 5) {
        PyErr_Format(PyExc_TypeError, "search(s, t, fwd, back, nactive) takes 5 arguments, "
                     "got %zd", nargs);
        return NULL;
    }
    long long s = PyLong_AsLongLong(args[0]);
    if (s == -1 && PyErr_Occurred()) return NULL;
    long long t = PyLong_AsLongLong(args[1]);
    if (t == -1 && PyErr_Occurred()) return NULL;
    Py_ssize_t nactive = PyLong_AsSsize_t(args[4]);
    if (nactive == -1 && PyErr_Occurred()) return NULL;
    if (s < 0 || s >= self->n || t < 0 || t >= self->n) {
        PyErr_Format(PyExc_IndexError, "cells %lld, %lld outside the grid of %zd cells", s, t,
                     self->n);
        return NULL;
    }
    if (self->busy) { /* another thread is in this workspace: its state is not shared */
        PyErr_SetString(PyExc_RuntimeError,
                         "Workspace.search called while another search runs on it (use one "
                         "workspace per thread, or a lock)");
        return NULL;
    }
    Py_buffer fv, bv;
    Py_ssize_t nf, nb;
    if (get_table(args[2], &fv, self->n, &nf, "fwd") < 0) return NULL;
    if (get_table(args[3], &bv, self->n, &nb, "back") < 0) {
        PyBuffer_Release(&fv);
        return NULL;
    }
    if (nf != nb) {
        PyErr_Format(PyExc_ValueError, "fwd has %zd landmarks, back %zd", nf, nb);
        PyBuffer_Release(&fv);
        PyBuffer_Release(&bv);
        return NULL;
    }
    int64_t expanded = 0;
    int state;
    self->busy = 1; /* set and cleared with the GIL held */
    Py_BEGIN_ALLOW_THREADS
    state = run_search(self, (int64_t)s, (int64_t)t, (const double *)fv.buf,
                       (const double *)bv.buf, nf, nactive, &expanded);
    Py_END_ALLOW_THREADS
    self->busy = 0;
    PyBuffer_Release(&fv);
    PyBuffer_Release(&bv);
    if (state < 0) return PyErr_NoMemory();
    if (state == 0) {
        PyObject *empty = PyByteArray_FromStringAndSize(NULL, 0);
        if (empty == NULL) return NULL;
        return Py_BuildValue("dLN", INFINITY, (long long)expanded, empty);
    }
    Py_ssize_t length = 1;
    for (int64_t node = t; node != s; node = self->cell[node].parent) length++;
    PyObject *path = PyByteArray_FromStringAndSize(NULL, length * 2 * (Py_ssize_t)sizeof(int64_t));
    if (path == NULL) return NULL;
    int64_t *p = (int64_t *)PyByteArray_AS_STRING(path);
    int64_t node = t;
    for (Py_ssize_t q = length - 1; q >= 0; q--) {
        p[2 * q] = node / self->cols;
        p[2 * q + 1] = node - (node / self->cols) * self->cols;
        node = self->cell[node].parent;
    }
    return Py_BuildValue("dLN", self->cell[t].g, (long long)expanded, path);
}

/* ``generation``: the query counter behind the stamps (readable and settable, for the test of
 * the wrap-around). */
static PyObject *Workspace_get_generation(Workspace *self, void *closure)
{
    return PyLong_FromLongLong((long long)self->gen);
}

static int Workspace_set_generation(Workspace *self, PyObject *value, void *closure)
{
    if (value == NULL) {
        PyErr_SetString(PyExc_TypeError, "generation cannot be deleted");
        return -1;
    }
    long long g = PyLong_AsLongLong(value);
    if (g == -1 && PyErr_Occurred()) return -1;
    if (g < 0 || g >= INT32_MAX / 2) {
        PyErr_Format(PyExc_ValueError, "generation %lld outside [0, 2^30)", g);
        return -1;
    }
    self->gen = (int64_t)g;
    return 0;
}

static PyGetSetDef Workspace_getset[] = {
    {"generation", (getter)Workspace_get_generation, (setter)Workspace_set_generation,
     "queries answered since the stamps were last reset", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyMethodDef Workspace_methods[] = {
    {"search", (PyCFunction)(void (*)(void))Workspace_search, METH_FASTCALL,
     "search(s, t, fwd, back, nactive) -> (cost, expanded, path bytearray of int64 (i, j))"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject WorkspaceType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "flowplan._gridsearch.Workspace",
    .tp_basicsize = sizeof(Workspace),
    .tp_dealloc = (destructor)Workspace_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Workspace(ec, rows, cols, resolution, hscale, mdi, mdj): A* state of one grid",
    .tp_methods = Workspace_methods,
    .tp_getset = Workspace_getset,
    .tp_init = (initproc)Workspace_init,
    .tp_new = PyType_GenericNew,
};

/* inflate_disk(strength, radius2, n, out): out[i, j] = flat index of the cell (i, j) takes its
 * flow field from: itself unless a cell within the disk di^2 + dj^2 <= radius2, |di|, |dj| <= n
 * is strictly stronger; then the first strongest in (di, dj) lexicographic order. Row offset by
 * row offset with a sliding-window maximum (a monotonic deque, first index on ties):
 * O(rows * cols * (2n + 1)). */
static PyObject *inflate_disk(PyObject *mod, PyObject *args)
{
    PyObject *so, *oo;
    double radius2;
    Py_ssize_t nn;
    if (!PyArg_ParseTuple(args, "OdnO", &so, &radius2, &nn, &oo)) return NULL;
    Py_buffer sb, ob;
    if (PyObject_GetBuffer(so, &sb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) < 0)
        return NULL;
    if (PyObject_GetBuffer(oo, &ob, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND |
                           PyBUF_WRITABLE) < 0) {
        PyBuffer_Release(&sb);
        return NULL;
    }
    PyObject *ret = NULL;
    if (strcmp(sb.format, "d") != 0 || sb.ndim != 2 || ob.ndim != 2 || ob.itemsize != 8 ||
        (strcmp(ob.format, "l") != 0 && strcmp(ob.format, "q") != 0) ||
        ob.shape[0] != sb.shape[0] || ob.shape[1] != sb.shape[1] || nn < 0) {
        PyErr_SetString(PyExc_ValueError, "inflate_disk: strength (rows, cols) float64 and "
                        "out (rows, cols) int64, n >= 0");
        goto end;
    }
    const Py_ssize_t rows = sb.shape[0], cols = sb.shape[1];
    const double *st = (const double *)sb.buf;
    int64_t *src = (int64_t *)ob.buf;
    double *best_s = malloc((size_t)(rows * cols) * sizeof(double) + 1);
    int64_t *dq = malloc((size_t)cols * sizeof(int64_t) + 1);
    double *wmax = malloc((size_t)cols * sizeof(double) + 1);
    int64_t *warg = malloc((size_t)cols * sizeof(int64_t) + 1);
    if (!best_s || !dq || !wmax || !warg) {
        free(best_s);
        free(dq);
        free(wmax);
        free(warg);
        PyErr_NoMemory();
        goto end;
    }
    Py_BEGIN_ALLOW_THREADS
    memcpy(best_s, st, (size_t)(rows * cols) * sizeof(double));
    for (Py_ssize_t q = 0; q < rows * cols; q++) src[q] = q;
    for (Py_ssize_t di = -nn; di <= nn; di++) {
        if ((double)(di * di) > radius2) continue;
        Py_ssize_t w = 0;
        while (w + 1 <= nn && (double)(di * di + (w + 1) * (w + 1)) <= radius2) w++;
        for (Py_ssize_t i = 0; i < rows; i++) {
            const Py_ssize_t ii = i + di;
            if (ii < 0 || ii >= rows) continue;
            const double *row = st + ii * cols;
            Py_ssize_t head = 0, tail = 0, nxt = 0;
            for (Py_ssize_t j = 0; j < cols; j++) {
                Py_ssize_t hi = j + w < cols - 1 ? j + w : cols - 1;
                while (nxt <= hi) {
                    const double x = row[nxt];
                    while (tail > head && row[dq[tail - 1]] < x) tail--; /* keep earlier equals */
                    dq[tail++] = nxt++;
                }
                while (dq[head] < j - w) head++;
                wmax[j] = row[dq[head]];
                warg[j] = dq[head];
            }
            double *bs = best_s + i * cols;
            int64_t *sr = src + i * cols;
            for (Py_ssize_t j = 0; j < cols; j++) {
                if (wmax[j] > bs[j]) {
                    bs[j] = wmax[j];
                    sr[j] = ii * cols + warg[j];
                }
            }
        }
    }
    Py_END_ALLOW_THREADS
    free(best_s);
    free(dq);
    free(wmax);
    free(warg);
    ret = Py_NewRef(Py_None);
end:
    PyBuffer_Release(&sb);
    PyBuffer_Release(&ob);
    return ret;
}

static PyMethodDef module_methods[] = {
    {"inflate_disk", inflate_disk, METH_VARARGS,
     "inflate_disk(strength, radius2, n, out): the flow field's source cell per cell"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "flowplan._gridsearch",
    "Grid A* and flow-layer disk inflation in C (see flowplan/_kernels.py).", -1,
    module_methods,
};

PyMODINIT_FUNC PyInit__gridsearch(void)
{
    if (PyType_Ready(&WorkspaceType) < 0) return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (m == NULL) return NULL;
    Py_INCREF(&WorkspaceType);
    if (PyModule_AddObject(m, "Workspace", (PyObject *)&WorkspaceType) < 0) {
        Py_DECREF(&WorkspaceType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
