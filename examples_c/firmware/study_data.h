/* Constant tables of the firmware study, generated on the host by
 * `cargo run --release --example firmware_tables` into study_data.c, so that
 * they occupy flash, not RAM. */
#ifndef BF_FIRMWARE_STUDY_DATA_H
#define BF_FIRMWARE_STUDY_DATA_H

#include <stdint.h>

#define FW_WIDTH 10
#define FW_HEIGHT 10
#define FW_CELLS (FW_WIDTH * FW_HEIGHT)
#define FW_HORIZON 25
#define FW_N 1000
#define FW_POOL 12
#define FW_CAL_REWARDS 4
#define FW_CAL_PER 5

/* A trajectory of `len` transitions: cells[0..=len], actions[0..len). */
typedef struct {
    uint8_t len;
    uint16_t cells[FW_HORIZON + 1];
    uint8_t actions[FW_HORIZON];
} fw_traj;

/* A comparison of fw_pool[a] and fw_pool[b]; `preferred` 0 = a, 1 = b. */
typedef struct {
    uint8_t a;
    uint8_t b;
    uint8_t preferred;
} fw_comparison;

/* The paper's world: this colour map, goal bottom-right, eps 0.1, T 25. */
extern const uint8_t fw_colours[FW_CELLS];
/* The simulated person: true reward and rationality per type. */
extern const float fw_theta_star[4];
extern const float fw_beta_star_demo;
extern const float fw_beta_star_comp;
/* Seed of the simulated person answering the rounds (bf_person_init). */
extern const uint64_t fw_person_seed;
/* One demonstration by the person of their own reward, from cell 0. */
extern const fw_traj fw_demo_star;
/* The hypothesis space: N super-Fibonacci points on S^3 (MODEL.md section 6). */
extern const float fw_thetas[FW_N][4];
/* Robot trajectories offered in the rounds (from cell 0). */
extern const fw_traj fw_pool[FW_POOL];
/* Calibration: rewards the person was asked to optimise, and the answers. */
extern const float fw_cal_theta[FW_CAL_REWARDS][4];
extern const fw_traj fw_cal_demos[FW_CAL_REWARDS][FW_CAL_PER];
extern const fw_comparison fw_cal_comparisons[FW_CAL_REWARDS][FW_CAL_PER];

#endif
