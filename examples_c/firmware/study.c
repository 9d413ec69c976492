/*
 * The firmware study: a betafit learner on the paper's configuration
 * (10 x 10 grid, N = 1000 hypotheses, T = 25) with only static storage and
 * the C API, as it runs on a Cortex-M4F (startup.c) and on a host (host.c).
 *
 * 1. Calibrate beta for demonstrations and for comparisons from the stored
 *    answers of a simulated person (study_data.c: 4 calibration rewards x 5
 *    answers per type, MODEL.md section 7).
 * 2. Observe one demonstration of the person's own reward.
 * 3. Ten rounds: select the comparison of largest expected information gain
 *    (section 9), ask the simulated person (bf_person_compare), update.
 * 4. Print the posterior mean and the regret (section 10).
 *
 * Every line printed is a result the test (tests/firmware.rs) compares
 * between the firmware and the host build. The exit status is 0, or the
 * bf_status of the first failed call.
 *
 * Query selection uses the study's own code (HOOK(select)): the C API's
 * bf_learner_select_comparison needs a prepared belief of 28 bytes per
 * hypothesis (28 000 bytes at N = 1000) of scratch, which does not fit the
 * 64 KiB RAM budget beside the learner's storage and the stack.
 */
#include <stddef.h>
#include <stdint.h>

#include "betafit.h"
#include "fwmath.h"
#include "out.h"
#include "platform.h"
#include "study_data.h"


#define ROUNDS 10
#define PAIRS (FW_POOL * (FW_POOL - 1) / 2)
#define START_CELL 0u

static bf_world world;
static bf_learner learner;
static bf_person person;
static bf_calibration calibration;
#define CAL_RECORDS (FW_CAL_REWARDS * FW_CAL_PER)
/* Lent to the learner; the calibration set uses it first (one phase at a time). */
static uint64_t storage[BF_LEARNER_STORAGE_WORDS(FW_N, FW_CELLS)];
_Static_assert(sizeof storage >= BF_CALIBRATION_STORAGE_BYTES(CAL_RECORDS, FW_CELLS),
               "the calibration set shares the learner's storage");
/* HOOK(select): a copy of the learner's log-weights for the study's own
 * information gain (see comparison_eig). */
static float log_weights[FW_N];
/* Features of the pool's trajectories (the designs of the rounds). */
static bf_features pool_features[FW_POOL];
/* Pairs (i, j), i < j, of pool trajectories already asked. */
static uint8_t asked[PAIRS];

#define CHECK(call)                                                            \
    do {                                                                       \
        bf_status s_ = (call);                                                 \
        if (s_ != BF_STATUS_OK) {                                              \
            return fail(#call, s_);                                            \
        }                                                                      \
    } while (0)

static int fail(const char *what, bf_status s)
{
    out_str("error: ");
    out_str(what);
    out_str(": ");
    out_str(bf_status_str(s));
    out_nl();
    return s != 0 ? (int)s : 1;
}

/* A failure of the study itself (not of a call): exit statuses above any
 * bf_status value. */
#define FW_EXIT_NO_QUERY 101
#define FW_EXIT_STACK 102

static int fail_study(const char *what, int code)
{
    out_str("error: ");
    out_str(what);
    out_nl();
    return code;
}

static bf_trajectory traj(const fw_traj *t)
{
    bf_trajectory v;
    v.cells = t->cells;
    v.n_cells = (size_t)t->len + 1u;
    v.actions = t->actions;
    v.n_actions = t->len;
    return v;
}

static bf_reward reward4(const float w[4])
{
    bf_reward r;
    for (int c = 0; c < 4; c++) {
        r.w[c] = w[c];
    }
    return r;
}

/*
 * Bayesian beta (MODEL.md 7b, the default 61-point grid) for one feedback
 * type from the stored calibration answers: a calibration set of the 4
 * rewards x 5 answers, fitted by bf_calibration_fit_bayes (its median).
 */
static int calibrate(bf_feedback kind, float *beta_out)
{
    CHECK(bf_calibration_init(&calibration, &world, CAL_RECORDS, storage, sizeof storage));
    for (int r = 0; r < FW_CAL_REWARDS; r++) {
        bf_reward theta = reward4(fw_cal_theta[r]);
        for (int i = 0; i < FW_CAL_PER; i++) {
            if (kind == BF_FEEDBACK_DEMONSTRATION) {
                bf_trajectory d = traj(&fw_cal_demos[r][i]);
                CHECK(bf_calibration_add_demonstration(&calibration, theta, &d));
            } else {
                const fw_comparison *c = &fw_cal_comparisons[r][i];
                bf_trajectory a = traj(&fw_pool[c->a]);
                bf_trajectory b = traj(&fw_pool[c->b]);
                CHECK(bf_calibration_add_comparison(&calibration, theta, &a, &b,
                                                    c->preferred ? BF_PREFER_B : BF_PREFER_A));
            }
        }
    }
    bf_beta_bayes fit;
    CHECK(bf_calibration_fit_bayes(&calibration, 0.5f, &fit));
    *beta_out = fit.median;
    out_str(kind == BF_FEEDBACK_DEMONSTRATION ? "calibration demonstration:"
                                              : "calibration comparison:");
    out_str(" beta=");
    out_f32(fit.median, 4);
    out_str(" q05=");
    out_f32(fit.q05, 4);
    out_str(" q95=");
    out_f32(fit.q95, 4);
    out_str(" true=");
    out_f32(kind == BF_FEEDBACK_DEMONSTRATION ? fw_beta_star_demo : fw_beta_star_comp, 4);
    out_nl();
    return 0;
}

/* Binary entropy of sigma(d) in nats: softplus(-|d|) + sigma(-|d|) |d|. */
static float entropy_sigmoid(float d)
{
    float a = d < 0.0f ? -d : d;
    float e = fw_expf(-a);
    return fw_softplusf(-a) + a * e / (1.0f + e);
}

static float entropy_bernoulli(float p)
{
    float h = 0.0f;
    if (p > 0.0f) {
        h -= p * fw_logf(p);
    }
    if (p < 1.0f) {
        h -= (1.0f - p) * fw_logf(1.0f - p);
    }
    return h;
}

/*
 * HOOK(select): expected information gain of comparing pool trajectories i
 * and j (MODEL.md 9, exact for two outcomes):
 *   EIG = H(sum_n w_n p_n) - sum_n w_n H(p_n),  p_n = sigma(beta (r_n(a) - r_n(b))).
 * Replace by the C API's selection entry point when it exists.
 */
static float comparison_eig(int i, int j, float beta)
{
    float dphi[4];
    for (int c = 0; c < 4; c++) {
        dphi[c] = pool_features[i].phi[c] - pool_features[j].phi[c];
    }
    float p_a = 0.0f;
    float h_cond = 0.0f;
    for (int n = 0; n < FW_N; n++) {
        float w = fw_expf(log_weights[n]);
        float d = beta * (fw_thetas[n][0] * dphi[0] + fw_thetas[n][1] * dphi[1] +
                          fw_thetas[n][2] * dphi[2] + fw_thetas[n][3] * dphi[3]);
        float e = fw_expf(-(d < 0.0f ? -d : d));
        float p = d >= 0.0f ? 1.0f / (1.0f + e) : e / (1.0f + e);
        p_a += w * p;
        h_cond += w * entropy_sigmoid(d);
    }
    if (p_a > 1.0f) {
        p_a = 1.0f;
    }
    float eig = entropy_bernoulli(p_a) - h_cond;
    return eig > 0.0f ? eig : 0.0f;
}

static int print_summary_entropy(void)
{
    bf_summary s;
    CHECK(bf_learner_summary(&learner, &s));
    out_str(" entropy=");
    out_f32(s.entropy, 6);
    out_nl();
    return 0;
}

int main(void)
{
    int rc;
    out_str("betafit firmware study: 10x10 grid, N=1000, T=25, ");
    out_str("betafit ");
    out_str(bf_version());
    out_nl();

    CHECK(bf_world_init_paper(&world, fw_colours, FW_CELLS));
    for (int i = 0; i < FW_POOL; i++) {
        bf_trajectory t = traj(&fw_pool[i]);
        CHECK(bf_world_features(&world, &t, 1.0f, &pool_features[i]));
    }

    /* 1. Calibration. */
    float beta_demo, beta_comp;
    if ((rc = calibrate(BF_FEEDBACK_DEMONSTRATION, &beta_demo)) != 0) {
        return rc;
    }
    if ((rc = calibrate(BF_FEEDBACK_COMPARISON, &beta_comp)) != 0) {
        return rc;
    }

    /* The learner proper, on the hypotheses in flash. */
    CHECK(bf_learner_init_hypotheses(&learner, &world, &fw_thetas[0][0], 4u * FW_N,
                                     storage, sizeof storage));
    CHECK(bf_learner_set_beta(&learner, BF_FEEDBACK_DEMONSTRATION, beta_demo));
    CHECK(bf_learner_set_beta(&learner, BF_FEEDBACK_COMPARISON, beta_comp));

    /* The simulated person who answers the rounds. */
    const float person_betas[4] = {fw_beta_star_demo, fw_beta_star_comp, 1.0f, 1.0f};
    CHECK(bf_person_init(&person, &world, reward4(fw_theta_star), person_betas, 4,
                         fw_person_seed));

    /* 2. One demonstration of the person's own reward. */
    bf_trajectory demo = traj(&fw_demo_star);
    CHECK(bf_learner_observe_demonstrations(&learner, &demo, 1));
    out_str("demonstration from cell 0:");
    if ((rc = print_summary_entropy()) != 0) {
        return rc;
    }

    /* 3. Active rounds over the comparisons of pool trajectories. */
    for (int round = 1; round <= ROUNDS; round++) {
        CHECK(bf_learner_log_weights(&learner, log_weights, FW_N));
        int best = -1, best_i = 0, best_j = 0;
        float best_eig = -1.0f;
        int k = 0;
        for (int i = 0; i < FW_POOL; i++) {
            for (int j = i + 1; j < FW_POOL; j++, k++) {
                if (asked[k]) {
                    continue;
                }
                float eig = comparison_eig(i, j, beta_comp);
                if (eig > best_eig) {
                    best_eig = eig;
                    best = k;
                    best_i = i;
                    best_j = j;
                }
            }
        }
        if (best < 0) {
            return fail_study("no query left", FW_EXIT_NO_QUERY);
        }
        asked[best] = 1;
        bf_trajectory a = traj(&fw_pool[best_i]);
        bf_trajectory b = traj(&fw_pool[best_j]);
        uint32_t preferred;
        CHECK(bf_person_compare(&person, &a, &b, &preferred));
        CHECK(bf_learner_observe_comparison(&learner, &a, &b, preferred));
        out_str("round ");
        out_i32(round);
        out_str(": query=comparison ");
        out_i32(best_i);
        out_str(" ");
        out_i32(best_j);
        out_str(" eig=");
        out_f32(best_eig, 6);
        out_str(" answer=");
        out_str(preferred == BF_PREFER_A ? "A" : "B");
        if ((rc = print_summary_entropy()) != 0) {
            return rc;
        }
    }

    /* 4. Results. */
    bf_summary s;
    CHECK(bf_learner_summary(&learner, &s));
    out_str("posterior mean:");
    for (int c = 0; c < 4; c++) {
        out_str(" ");
        out_f32(s.mean[c], 6);
    }
    out_nl();
    out_str("true reward:");
    for (int c = 0; c < 4; c++) {
        out_str(" ");
        out_f32(fw_theta_star[c], 6);
    }
    out_nl();
    bf_regret reg;
    CHECK(bf_learner_regret(&learner, reward4(fw_theta_star), START_CELL, &reg));
    out_str("regret: normalised=");
    out_f32(reg.normalised, 6);
    out_str(" r_true=");
    out_f32(reg.r_true, 4);
    out_str(" r_hat=");
    out_f32(reg.r_hat, 4);
    out_str(" r_rand=");
    out_f32(reg.r_rand, 4);
    out_str(" mse=");
    out_f32(reg.reward_mse, 6);
    out_nl();

    size_t reserved = platform_stack_reserved();
    if (reserved > 0) {
        size_t hwm = platform_stack_high_water();
        out_str("stack high-water mark: ");
        out_u32((uint32_t)hwm);
        out_str(" of ");
        out_u32((uint32_t)reserved);
        out_str(" bytes\n");
        /* The bottom word was overwritten: the stack ran off RAM, where the
         * machine ignores writes, so the results above cannot be trusted. */
        if (hwm >= reserved) {
            return fail_study("stack overflow (raise BF_STACK_SIZE)", FW_EXIT_STACK);
        }
    }
    out_str("status: 0\n");
    return 0;
}
