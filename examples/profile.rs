//! Runs one operation a given number of times, for instruction counting:
//! `valgrind --tool=callgrind target/release/examples/profile demo 3`.

use betafit::feedback::Observation;
use betafit::posterior::{super_fibonacci, Posterior};
use betafit::rng::SplitMix64;
use betafit::world::random_colours;
use betafit::{plan, sample, Vec4, World};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let op = args.get(1).map(String::as_str).unwrap_or("demo");
    let reps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mut colours = [0u8; 100];
    random_colours(1, &mut colours);
    let world = World::paper(&colours);
    let mut thetas = vec![Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = vec![0.0f32; 1000];
    let mut ws = Box::new(plan::workspace());
    let mut table = vec![0.0f32; plan::value_table_len(&world)];
    let mut rng = SplitMix64::new(7);
    let agent = plan::Agent::new(thetas[123], 1.0);
    let demo = sample::demonstration(&world, &agent, 0, &mut ws[..], &mut table, &mut rng).unwrap();
    let mut post = Posterior::uniform(&thetas, &mut logw).unwrap();
    let demos = [demo];
    for _ in 0..reps {
        match op {
            "demo" => post
                .update(
                    &world,
                    1.0,
                    &Observation::Demonstrations(&demos),
                    &mut ws[..],
                )
                .unwrap(),
            other => panic!("unknown operation {other}"),
        }
    }
    println!("entropy {}", post.summary().entropy);
}
