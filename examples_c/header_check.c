/*
 * header_check.c: what a C program may rely on in betafit.h, checked against
 * the library it links.
 *
 * - Every float limit macro, stored in a float, equals itself (it is a float
 *   literal: a double literal such as 1.0e-6 is not the float 1.0e-6f, and
 *   `float b = BF_BETA_MIN; b >= BF_BETA_MIN` would be false) and is accepted
 *   by the call it bounds, which hands it back unchanged.
 *
 * - BF_VERSION ("MAJOR.MINOR.PATCH", from BF_VERSION_MAJOR, _MINOR, _PATCH,
 *   which #if can test) is the linked library's bf_version().
 * - A cell is a bf_cell everywhere, and BF_START_RANDOM is one: a start the
 *   generator accepts, which no cell of a world equals.
 *
 * Prints one "ok <check>" line per check and exits 0, or names the first
 * failed check on stderr and exits 1. tests/c_programs.rs runs it (plain and
 * with sanitizers).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "betafit.h"

static int failed;

static void check(int ok, const char *what) {
    if (ok) {
        printf("ok %s\n", what);
    } else {
        fprintf(stderr, "FAILED: %s\n", what);
        failed = 1;
    }
}

#define N_HYPOTHESES 8
#define N_CELLS 100

static bf_world world;
static bf_learner learner;
static uint64_t storage[BF_LEARNER_STORAGE_WORDS(N_HYPOTHESES, N_CELLS)];
static bf_marginal marginal;
static uint64_t marginal_storage[BF_MARGINAL_STORAGE_WORDS(N_HYPOTHESES, BF_BETA_GRID_POINTS,
                                                           N_CELLS)];
static float hypotheses[4 * N_HYPOTHESES];

/* A float limit macro stored in a float compares equal to the macro. */
#define SAME_AS_FLOAT(m)                                                                      \
    do {                                                                                      \
        float x_ = (m);                                                                       \
        check(x_ == (m) && x_ >= (m) && x_ <= (m), #m " stored in a float equals " #m);        \
    } while (0)

static void float_limits(void) {
    SAME_AS_FLOAT(BF_BETA_MIN);
    SAME_AS_FLOAT(BF_BETA_MAX);
    SAME_AS_FLOAT(BF_MAX_MAGNITUDE);
    SAME_AS_FLOAT(BF_BETA_GRID_MIN);
    SAME_AS_FLOAT(BF_BETA_GRID_MAX);
    SAME_AS_FLOAT(BF_BETA_GRID_PRIOR_MEAN);
    SAME_AS_FLOAT(BF_BETA_GRID_PRIOR_SD);

    /* The beta bounds are accepted by the setter and read back unchanged. */
    const float betas[2] = {BF_BETA_MIN, BF_BETA_MAX};
    for (int i = 0; i < 2; i++) {
        float b = betas[i], got = -1.0f;
        int ok = bf_learner_set_beta(&learner, BF_FEEDBACK_COMPARISON, b) == BF_STATUS_OK &&
                 bf_learner_get_beta(&learner, BF_FEEDBACK_COMPARISON, &got) == BF_STATUS_OK &&
                 got == b && b >= BF_BETA_MIN && b <= BF_BETA_MAX;
        check(ok, i == 0 ? "bf_learner_set_beta(BF_BETA_MIN) is OK and kept"
                         : "bf_learner_set_beta(BF_BETA_MAX) is OK and kept");
    }

    /* The magnitude bound is a valid reward weight, either sign. */
    bf_reward a = {{BF_MAX_MAGNITUDE, -BF_MAX_MAGNITUDE, 0.0f, 0.0f}};
    bf_reward z = {{0.0f, 0.0f, 0.0f, 0.0f}};
    float mse = -1.0f;
    check(bf_reward_mse(a, z, &mse) == BF_STATUS_OK && mse > 0.0f,
          "a reward of +-BF_MAX_MAGNITUDE is accepted");

    /* The default beta grid is the grid of the BF_BETA_GRID_* macros, and a
     * grid built from them, or spanning [BF_BETA_MIN, BF_BETA_MAX], is accepted. */
    bf_beta_grid g;
    int ok = bf_marginal_init(&marginal, &world, N_HYPOTHESES, marginal_storage,
                              sizeof marginal_storage) == BF_STATUS_OK &&
             bf_marginal_grid(&marginal, &g) == BF_STATUS_OK;
    check(ok && g.beta_min == BF_BETA_GRID_MIN && g.beta_max == BF_BETA_GRID_MAX &&
              g.points == BF_BETA_GRID_POINTS && g.prior_mean == BF_BETA_GRID_PRIOR_MEAN &&
              g.prior_sd == BF_BETA_GRID_PRIOR_SD,
          "the default grid is BF_BETA_GRID_MIN, _MAX, _POINTS, _PRIOR_MEAN, _PRIOR_SD");
    const bf_beta_grid grids[2] = {
        {BF_BETA_GRID_MIN, BF_BETA_GRID_MAX, BF_BETA_GRID_POINTS, BF_BETA_GRID_PRIOR_MEAN,
         BF_BETA_GRID_PRIOR_SD},
        {BF_BETA_MIN, BF_BETA_MAX, 2, 0.0f, 1.0f},
    };
    for (int i = 0; i < 2; i++) {
        bf_beta_grid back;
        ok = bf_marginal_init_custom(&marginal, &world, hypotheses, 4 * N_HYPOTHESES, &grids[i],
                                     marginal_storage, sizeof marginal_storage) == BF_STATUS_OK &&
             bf_marginal_grid(&marginal, &back) == BF_STATUS_OK &&
             memcmp(&back, &grids[i], sizeof back) == 0;
        check(ok, i == 0 ? "a grid of the BF_BETA_GRID_* macros is accepted and kept"
                         : "a grid over [BF_BETA_MIN, BF_BETA_MAX] is accepted and kept");
    }
}

#if !defined(BF_VERSION_MAJOR) || !defined(BF_VERSION_MINOR) || !defined(BF_VERSION_PATCH) || \
    BF_VERSION_MAJOR < 0 || BF_VERSION_MINOR < 0 || BF_VERSION_PATCH < 0
#error "BF_VERSION_MAJOR, _MINOR and _PATCH are integer macros"
#endif

static void version(void) {
    const char *lib = bf_version();
    check(lib != NULL && strcmp(lib, BF_VERSION) == 0, "bf_version() is BF_VERSION");
    char built[32];
    snprintf(built, sizeof built, "%d.%d.%d", BF_VERSION_MAJOR, BF_VERSION_MINOR,
             BF_VERSION_PATCH);
    check(strcmp(built, BF_VERSION) == 0, "BF_VERSION is BF_VERSION_MAJOR.MINOR.PATCH");
    printf("version %s\n", BF_VERSION);
}

/* The cells of a trajectory, the offered starts and the start parameters are
 * one type, and BF_START_RANDOM is a value of it that no world has. */
static uint64_t scratch[32 * 1024];
static void start_cells(void) {
    bf_trajectory t;
    bf_offers o;
    _Static_assert(sizeof t.cells[0] == sizeof(bf_cell), "trajectory cells are bf_cell");
    _Static_assert(sizeof o.starts[0] == sizeof(bf_cell), "offered starts are bf_cell");
    (void)t;
    (void)o;
    bf_cell r = BF_START_RANDOM;
    check(r == BF_START_RANDOM && r >= BF_MAX_CELLS, "BF_START_RANDOM is a bf_cell beyond every cell");
    size_t need = 0;
    bf_cell cells[2 * 26];
    uint8_t actions[2 * 25];
    size_t lens[2];
    int ok = bf_learner_generate_scratch_size(&learner, 2, &need) == BF_STATUS_OK &&
             need <= sizeof scratch &&
             bf_learner_generate_trajectories(&learner, 1.0f, BF_START_RANDOM, 3, scratch,
                                              sizeof scratch, cells, 2 * 26, actions, 2 * 25,
                                              lens, 2) == BF_STATUS_OK &&
             bf_learner_generate_trajectories(&learner, 1.0f, (bf_cell)(N_CELLS - 1), 3, scratch,
                                              sizeof scratch, cells, 2 * 26, actions, 2 * 25,
                                              lens, 2) == BF_STATUS_OK &&
             bf_learner_generate_trajectories(&learner, 1.0f, (bf_cell)N_CELLS, 3, scratch,
                                              sizeof scratch, cells, 2 * 26, actions, 2 * 25,
                                              lens, 2) == BF_STATUS_START_OUT_OF_RANGE;
    check(ok, "generation takes a bf_cell start: BF_START_RANDOM, the last cell, not one past");
}

int main(void) {
    uint8_t colours[N_CELLS];
    if (bf_colours_random(7, colours, N_CELLS) != BF_STATUS_OK ||
        bf_world_init_paper(&world, colours, N_CELLS) != BF_STATUS_OK ||
        bf_learner_init(&learner, &world, N_HYPOTHESES, storage, sizeof storage) !=
            BF_STATUS_OK ||
        bf_hypotheses_fibonacci(hypotheses, 4 * N_HYPOTHESES) != BF_STATUS_OK) {
        fprintf(stderr, "FAILED: setting up the world and learner\n");
        return 1;
    }
    float_limits();
    version();
    start_cells();
    return failed;
}
