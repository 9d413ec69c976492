/*
 * quickstart.c: a simulated study through the C API, deterministic for a seed.
 *
 * The paper's world (10 x 10, colours from the seed), 1000 super-Fibonacci
 * hypotheses, and a simulated person with true reward (0.5, -0.5, 0.5, -0.5)
 * and true beta 0.1 / 10 / 1 for demonstrations / comparisons / e-stops. The
 * learner assumes the default beta = 1 for every type. Candidate trajectories
 * for comparisons and e-stops come from four "robots" (one per colour) that
 * demonstrate from cell 0. The study: 1 demonstration, 4 comparisons, 4 e-stops,
 * printing the posterior after each; then the posterior mean, MAP, entropy and
 * regret. tests/c_programs.rs runs the same study through the Rust API and
 * checks every printed number; examples_c/betafit.py prints the same lines.
 *
 * Usage: quickstart [seed]   (default 7)
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>

#include "betafit.h"

#define CHECK(call)                                                                   \
    do {                                                                              \
        bf_status s_ = (call);                                                        \
        if (s_ != BF_STATUS_OK) {                                                     \
            fprintf(stderr, "%s:%d: %s: %s\n", __FILE__, __LINE__, #call,            \
                    bf_status_str(s_));                                               \
            exit(1);                                                                  \
        }                                                                             \
    } while (0)

#define N_HYPOTHESES 1000
#define N_CELLS 100
#define N_CANDIDATES 8

/* A trajectory with its own arrays. */
typedef struct {
    bf_cell cells[BF_MAX_HORIZON + 1];
    uint8_t actions[BF_MAX_HORIZON];
    size_t n_actions;
} path;

static bf_trajectory view(const path *p) {
    bf_trajectory t = {p->cells, p->n_actions + 1, p->actions, p->n_actions};
    return t;
}

static bf_world world;
static bf_learner learner;
static uint64_t storage[BF_LEARNER_STORAGE_WORDS(N_HYPOTHESES, N_CELLS)];
static float scratch[3 * 8 * N_CELLS + (25 + 1) * N_CELLS];

static void demonstrate(bf_person *who, path *out) {
    CHECK(bf_person_demonstrate(who, 0, scratch, sizeof scratch / sizeof scratch[0], out->cells,
                                BF_MAX_HORIZON + 1, out->actions, BF_MAX_HORIZON,
                                &out->n_actions));
}

static void report(int step, const char *what) {
    bf_summary s;
    CHECK(bf_learner_summary(&learner, &s));
    printf("obs %d %s entropy %.6f map %" PRIu32 "\n", step, what, s.entropy, s.map_index);
}

int main(int argc, char **argv) {
    uint64_t seed = argc > 1 ? strtoull(argv[1], NULL, 10) : 7;
    uint8_t colours[N_CELLS];
    CHECK(bf_colours_random(seed, colours, N_CELLS));
    CHECK(bf_world_init_paper(&world, colours, N_CELLS));

    size_t need = 0;
    CHECK(bf_learner_storage_size(&world, N_HYPOTHESES, &need));
    if (need > sizeof storage) {
        fprintf(stderr, "storage: %zu bytes needed, %zu given\n", need, sizeof storage);
        return 1;
    }
    CHECK(bf_learner_init(&learner, &world, N_HYPOTHESES, storage, sizeof storage));

    const bf_reward truth = {{0.5f, -0.5f, 0.5f, -0.5f}};
    const float person_betas[BF_FEEDBACK_TYPES] = {0.1f, 10.0f, 1.0f, 1.0f};
    bf_person person;
    CHECK(bf_person_init(&person, &world, truth, person_betas, BF_FEEDBACK_TYPES, seed));

    /* Candidate trajectories: two demonstrations by each of four robots. */
    path candidates[N_CANDIDATES];
    const float robot_betas[BF_FEEDBACK_TYPES] = {1.0f, 1.0f, 1.0f, 1.0f};
    for (int r = 0; r < 4; r++) {
        bf_reward w = {{0.0f, 0.0f, 0.0f, 0.0f}};
        w.w[r] = 1.0f;
        bf_person robot;
        CHECK(bf_person_init(&robot, &world, w, robot_betas, BF_FEEDBACK_TYPES,
                             seed + 1 + (uint64_t)r));
        demonstrate(&robot, &candidates[2 * r]);
        demonstrate(&robot, &candidates[2 * r + 1]);
    }

    int step = 0;
    path demo;
    demonstrate(&person, &demo);
    bf_trajectory d = view(&demo);
    CHECK(bf_learner_observe_demonstration(&learner, &d));
    printf("demonstration length %zu\n", demo.n_actions);
    report(step++, "demonstration");

    for (int k = 0; k < 4; k++) {
        bf_trajectory a = view(&candidates[2 * k]), b = view(&candidates[2 * k + 1]);
        uint32_t preferred;
        CHECK(bf_person_compare(&person, &a, &b, &preferred));
        CHECK(bf_learner_observe_comparison(&learner, &a, &b, preferred));
        printf("comparison %d preferred %s\n", k, preferred == BF_PREFER_A ? "A" : "B");
        report(step++, "comparison");
    }
    for (int k = 0; k < 4; k++) {
        bf_trajectory t = view(&candidates[k]);
        size_t stop;
        CHECK(bf_person_estop(&person, &t, &stop));
        CHECK(bf_learner_observe_estop(&learner, &t, stop));
        printf("estop %d stop %zu of %zu\n", k, stop, candidates[k].n_actions);
        report(step++, "estop");
    }

    bf_summary s;
    bf_regret r;
    CHECK(bf_learner_summary(&learner, &s));
    CHECK(bf_learner_regret(&learner, truth, 0, &r));
    printf("mean %.6f %.6f %.6f %.6f\n", s.mean[0], s.mean[1], s.mean[2], s.mean[3]);
    printf("map %" PRIu32 " theta %.6f %.6f %.6f %.6f\n", s.map_index, s.map_theta[0],
           s.map_theta[1], s.map_theta[2], s.map_theta[3]);
    printf("entropy %.6f\n", s.entropy);
    printf("regret %.6f mse %.6f\n", r.normalised, r.reward_mse);
    return 0;
}
