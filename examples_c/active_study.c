/*
 * active_study.c: an active study through the C API (MODEL.md §9), deterministic
 * for a seed.
 *
 * The paper's world (10 x 10, colours from the seed), 1000 super-Fibonacci
 * hypotheses, and a simulated person with true reward (0.5, -0.5, 0.5, -0.5)
 * and true beta 1 / 10 / 1 for demonstrations / comparisons / e-stops, which
 * the learner knows (as if fitted). Each round the controller makes candidate
 * questions from the posterior (8 trajectories sampled from the soft policies
 * of drawn hypotheses: 4 comparisons of consecutive pairs and 8 e-stops, plus
 * demonstrations from 3 start cells), asks the one of largest expected
 * information gain per second of the person's time (a demonstration costs 2 s,
 * a comparison or an e-stop 1 s), and updates with the answer. It prints
 * what it asked, why (each type's best EIG), and the posterior after each round.
 * tests/c_programs.rs runs the same study through the Rust API
 * (examples/shared/active_study.rs) and checks every printed number.
 *
 * Usage: active_study [seed]   (default 7)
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
#define HORIZON 25
#define K 8      /* candidate trajectories per round */
#define ROUNDS 6
#define SAMPLES 4 /* Monte Carlo samples per demonstration start */

static bf_world world;
static bf_learner learner;
static uint64_t storage[BF_LEARNER_STORAGE_WORDS(N_HYPOTHESES, N_CELLS)];
/* Scratch for selection and generation (their *_scratch_size says how much). */
static uint64_t scratch[24 * 1024];
static float person_scratch[3 * 8 * N_CELLS + (HORIZON + 1) * N_CELLS];

/* The candidates of one round, in the layout bf_learner_generate_trajectories writes. */
static bf_cell cells[K * (HORIZON + 1)];
static uint8_t actions[K * HORIZON];
static size_t lens[K];

static bf_trajectory candidate(int j) {
    bf_trajectory t = {&cells[j * (HORIZON + 1)], lens[j] + 1, &actions[j * HORIZON], lens[j]};
    return t;
}

static const char *const KIND[BF_FEEDBACK_TYPES] = {"demonstration", "comparison", "estop",
                                                    "choice"};

int main(int argc, char **argv) {
    uint64_t seed = argc > 1 ? strtoull(argv[1], NULL, 10) : 7;
    uint8_t colours[N_CELLS];
    CHECK(bf_colours_random(seed, colours, N_CELLS));
    CHECK(bf_world_init_paper(&world, colours, N_CELLS));
    CHECK(bf_learner_init(&learner, &world, N_HYPOTHESES, storage, sizeof storage));
    const float betas[BF_FEEDBACK_TYPES] = {1.0f, 10.0f, 1.0f, 1.0f};
    for (uint32_t k = 0; k < BF_FEEDBACK_TYPES; k++) {
        CHECK(bf_learner_set_beta(&learner, k, betas[k]));
    }
    const bf_reward truth = {{0.5f, -0.5f, 0.5f, -0.5f}};
    bf_person person;
    CHECK(bf_person_init(&person, &world, truth, betas, BF_FEEDBACK_TYPES, seed));

    const bf_cell starts[3] = {0, 45, 90};
    for (int round = 1; round <= ROUNDS; round++) {
        size_t need = 0;
        CHECK(bf_learner_generate_scratch_size(&learner, K, &need));
        if (need > sizeof scratch) {
            fprintf(stderr, "scratch: %zu bytes needed, %zu given\n", need, sizeof scratch);
            return 1;
        }
        CHECK(bf_learner_generate_trajectories(&learner, 1.0f, 0, seed + (uint64_t)round,
                                               scratch, sizeof scratch, cells, K * (HORIZON + 1),
                                               actions, K * HORIZON, lens, K));
        bf_comparison pairs[K / 2];
        bf_trajectory estops[K];
        for (int j = 0; j < K; j++) {
            estops[j] = candidate(j);
        }
        for (int j = 0; j < K / 2; j++) {
            pairs[j].a = candidate(2 * j);
            pairs[j].b = candidate(2 * j + 1);
        }
        bf_offers offers = {starts, 3, SAMPLES, 2.0f, pairs, K / 2, 1.0f,
                            estops, K, 1.0f, NULL, 0, 0.0f};
        CHECK(bf_learner_select_scratch_size(&learner, &offers, &need));
        if (need > sizeof scratch) {
            fprintf(stderr, "scratch: %zu bytes needed, %zu given\n", need, sizeof scratch);
            return 1;
        }
        bf_selection sel;
        CHECK(bf_learner_select(&learner, &offers, seed + 100 + (uint64_t)round, scratch,
                                sizeof scratch, &sel));
        printf("round %d ask %s %" PRIu32 " eig %.6f best %.6f %.6f %.6f\n", round,
               KIND[sel.kind], sel.index, sel.eig, sel.best_eig[0], sel.best_eig[1],
               sel.best_eig[2]);

        if (sel.kind == BF_FEEDBACK_DEMONSTRATION) {
            bf_cell c[BF_MAX_HORIZON + 1];
            uint8_t a[BF_MAX_HORIZON];
            size_t n;
            CHECK(bf_person_demonstrate(&person, starts[sel.index], person_scratch,
                                        sizeof person_scratch / sizeof person_scratch[0], c,
                                        BF_MAX_HORIZON + 1, a, BF_MAX_HORIZON, &n));
            bf_trajectory d = {c, n + 1, a, n};
            CHECK(bf_learner_observe_demonstration(&learner, &d));
            printf("answer: demonstration of %zu steps\n", n);
        } else if (sel.kind == BF_FEEDBACK_COMPARISON) {
            uint32_t preferred;
            CHECK(bf_person_compare(&person, &pairs[sel.index].a, &pairs[sel.index].b,
                                    &preferred));
            CHECK(bf_learner_observe_comparison(&learner, &pairs[sel.index].a,
                                                &pairs[sel.index].b, preferred));
            printf("answer: preferred %s\n", preferred == BF_PREFER_A ? "A" : "B");
        } else {
            size_t stop;
            CHECK(bf_person_estop(&person, &estops[sel.index], &stop));
            CHECK(bf_learner_observe_estop(&learner, &estops[sel.index], stop));
            printf("answer: stop %zu of %zu\n", stop, lens[sel.index]);
        }
        bf_summary s;
        CHECK(bf_learner_summary(&learner, &s));
        printf("entropy %.6f map %" PRIu32 "\n", s.entropy, s.map_index);
    }

    bf_summary s;
    bf_regret r;
    CHECK(bf_learner_summary(&learner, &s));
    CHECK(bf_learner_regret(&learner, truth, 0, &r));
    printf("mean %.6f %.6f %.6f %.6f\n", s.mean[0], s.mean[1], s.mean[2], s.mean[3]);
    printf("regret %.6f mse %.6f\n", r.normalised, r.reward_mse);
    return 0;
}
