/*
 * firmware_loop.c: a firmware-style main loop over the C API.
 *
 * Static storage only (no malloc/free/calloc/realloc anywhere: tests/c_programs.rs
 * checks the linked program's undefined symbols). Once per tick the loop polls a
 * queue of simulated button presses (a person comparing two of the robot's routes,
 * or pressing e-stop while the robot drives one), applies it to the learner, and
 * prints the posterior; every SAVE_EVERY ticks it saves the learner's image to
 * "flash". At RESET_TICK it simulates a power loss (RAM wiped), re-initialises,
 * and restores the posterior from flash: the presses since the last save are lost,
 * and the restored posterior equals the saved one bit for bit.
 *
 * TODO(active): once query selection lands, choose which pair to show with
 * bf_learner_select_* each tick instead of the fixed queue below.
 */
#include <inttypes.h>
#include <stdio.h>
#include <string.h>

#include "betafit.h"

#define N_HYPOTHESES 1000
#define N_CELLS 100
#define N_TICKS 16
#define SAVE_EVERY 4
#define RESET_TICK 9

_Static_assert(sizeof(bf_learner) == 8 * BF_LEARNER_WORDS, "bf_learner is u64 words");

static bf_world world;
static bf_learner learner;
static uint64_t storage[BF_LEARNER_STORAGE_WORDS(N_HYPOTHESES, N_CELLS)];
static uint8_t flash[BF_LEARNER_IMAGE_BYTES(N_HYPOTHESES)];
static size_t flash_len;
static uint32_t flash_tick;

/* Four routes of the robot from cell 0 to the goal (cell 99), built at start-up. */
#define N_ROUTES 4
static bf_cell route_cells[N_ROUTES][BF_MAX_HORIZON + 1];
static uint8_t route_actions[N_ROUTES][BF_MAX_HORIZON];
static size_t route_len[N_ROUTES];

enum { UP = 0, DOWN = 1, LEFT = 2, RIGHT = 3 };

/* Route r as a sequence of intended moves: "R" right, "D" down. */
static const char *const route_moves[N_ROUTES] = {
    "RRRRRRRRRDDDDDDDDD", /* along the top, then down the right side */
    "DDDDDDDDDRRRRRRRRR", /* down the left side, then along the bottom */
    "RDRDRDRDRDRDRDRDRD", /* the diagonal staircase */
    "RRRRRDDDDDDDDDRRRR", /* through the middle */
};

static void build_routes(void) {
    for (int r = 0; r < N_ROUTES; r++) {
        bf_cell cell = 0;
        size_t n = 0;
        route_cells[r][0] = cell;
        for (const char *m = route_moves[r]; *m; m++, n++) {
            uint8_t a = *m == 'R' ? RIGHT : DOWN;
            cell = (bf_cell)(a == RIGHT ? cell + 1 : cell + 10);
            route_actions[r][n] = a;
            route_cells[r][n + 1] = cell;
        }
        route_len[r] = n;
    }
}

static bf_trajectory route(int r) {
    bf_trajectory t = {route_cells[r], route_len[r] + 1, route_actions[r], route_len[r]};
    return t;
}

/* The queue of simulated button presses. */
typedef enum { PRESS_COMPARE, PRESS_ESTOP } press_kind;
typedef struct {
    uint32_t tick;
    press_kind kind;
    uint8_t a, b;    /* routes shown (b unused for an e-stop) */
    uint8_t answer;  /* BF_PREFER_A / BF_PREFER_B, or the stop time */
} press;

static const press queue[] = {
    {0, PRESS_COMPARE, 0, 1, BF_PREFER_B},  {1, PRESS_ESTOP, 0, 0, 3},
    {2, PRESS_COMPARE, 2, 3, BF_PREFER_A},  {4, PRESS_COMPARE, 0, 2, BF_PREFER_B},
    {5, PRESS_ESTOP, 3, 0, 12},             {6, PRESS_COMPARE, 1, 3, BF_PREFER_A},
    {8, PRESS_COMPARE, 0, 3, BF_PREFER_B},  {9, PRESS_ESTOP, 1, 0, 18},
    {10, PRESS_COMPARE, 1, 2, BF_PREFER_A}, {12, PRESS_ESTOP, 2, 0, 7},
    {13, PRESS_COMPARE, 2, 0, BF_PREFER_A}, {15, PRESS_COMPARE, 3, 1, BF_PREFER_B},
};
static size_t queue_head;

static int fail(const char *what, bf_status s) {
    printf("error: %s: %s\n", what, bf_status_str(s));
    return 1;
}

static int boot(void) {
    uint8_t colours[N_CELLS];
    bf_status s = bf_colours_random(3, colours, N_CELLS);
    if (s == BF_STATUS_OK) s = bf_world_init_paper(&world, colours, N_CELLS);
    if (s == BF_STATUS_OK) s = bf_learner_init(&learner, &world, N_HYPOTHESES, storage, sizeof storage);
    if (s == BF_STATUS_OK) s = bf_learner_set_beta(&learner, BF_FEEDBACK_COMPARISON, 2.0f);
    if (s == BF_STATUS_OK) s = bf_learner_set_beta(&learner, BF_FEEDBACK_ESTOP, 0.5f);
    return s == BF_STATUS_OK ? 0 : fail("boot", s);
}

static void print_posterior(const char *label, uint32_t tick) {
    bf_summary sum;
    if (bf_learner_summary(&learner, &sum) != BF_STATUS_OK) return;
    uint32_t n_comp = 0, n_estop = 0;
    bf_learner_observation_count(&learner, BF_FEEDBACK_COMPARISON, &n_comp);
    bf_learner_observation_count(&learner, BF_FEEDBACK_ESTOP, &n_estop);
    printf("%s %" PRIu32 " obs %" PRIu32 "+%" PRIu32 " entropy %.6f map %" PRIu32
           " mean %.6f %.6f %.6f %.6f\n",
           label, tick, n_comp, n_estop, sum.entropy, sum.map_index, sum.mean[0], sum.mean[1],
           sum.mean[2], sum.mean[3]);
}

int main(void) {
    size_t need = 0;
    build_routes();
    if (boot()) return 1;
    bf_status s = bf_learner_storage_size(&world, N_HYPOTHESES, &need);
    if (s != BF_STATUS_OK) return fail("storage size", s);
    printf("static RAM: storage %zu (needed %zu) + learner %zu + world %zu + flash image %zu bytes\n",
           sizeof storage, need, sizeof learner, sizeof world, sizeof flash);

    for (uint32_t tick = 0; tick < N_TICKS; tick++) {
        /* Poll the button queue: at most one press per tick. */
        if (queue_head < sizeof queue / sizeof queue[0] && queue[queue_head].tick == tick) {
            const press *p = &queue[queue_head++];
            bf_trajectory a = route(p->a), b = route(p->b);
            s = p->kind == PRESS_COMPARE
                    ? bf_learner_observe_comparison(&learner, &a, &b, p->answer)
                    : bf_learner_observe_estop(&learner, &a, p->answer);
            if (s != BF_STATUS_OK) return fail("observe", s);
        }
        print_posterior("tick", tick);

        if ((tick + 1) % SAVE_EVERY == 0) {
            s = bf_learner_save(&learner, flash, sizeof flash, &flash_len);
            if (s != BF_STATUS_OK) return fail("save", s);
            flash_tick = tick;
            printf("saved %zu bytes at tick %" PRIu32 "\n", flash_len, tick);
        }

        if (tick == RESET_TICK) {
            /* Power loss: RAM is gone, flash survives. */
            memset(&learner, 0, sizeof learner);
            memset(storage, 0, sizeof storage);
            memset(&world, 0, sizeof world);
            if (boot()) return 1;
            s = bf_learner_load(&learner, flash, flash_len);
            if (s != BF_STATUS_OK) return fail("load", s);
            print_posterior("restored", flash_tick);
            /* A damaged flash record is refused and leaves the learner as it is. */
            flash[flash_len / 2] ^= 0x01;
            s = bf_learner_load(&learner, flash, flash_len);
            printf("corrupted image: %s\n", bf_status_str(s));
            flash[flash_len / 2] ^= 0x01;
        }
    }
    print_posterior("final", N_TICKS);
    return 0;
}
