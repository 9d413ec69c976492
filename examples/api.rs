use betafit::plan;
use betafit::posterior::super_fibonacci;
use betafit::{Error, Observation, Posterior, Preference, Trajectory, Vec4, World, LANES};

fn main() -> Result<(), Error> {
    // The paper's 10 x 10 world (goal bottom-right, eps = 0.1, T = 25) from a colour map.
    let mut colours = [0u8; 100];
    betafit::world::random_colours(1, &mut colours);
    let world = World::paper(&colours);

    // 1000 unit reward vectors (super-Fibonacci), a uniform prior, a workspace.
    let mut thetas = [Vec4::ZERO; 1000];
    super_fibonacci(&mut thetas);
    let mut logw = [0.0f32; 1000];
    let mut ws = vec![[0.0f32; LANES]; plan::workspace_len(&world)];
    let mut post = Posterior::uniform(&thetas, &mut logw)?;

    // A demonstration (cells s_0..s_L, actions 0 Up, 1 Down, 2 Left, 3 Right), beta 1.
    let demo = Trajectory::new(&[0, 1, 2, 12], &[3, 3, 1])?;
    post.update(&world, 1.0, &Observation::Demonstrations(&[demo]), &mut ws)?;

    // A comparison in which the person preferred B, with the comparisons' beta.
    let a = Trajectory::new(&[0, 10, 20], &[1, 1])?;
    let b = Trajectory::new(&[0, 1, 11], &[3, 1])?;
    let cmp = Observation::Comparison {
        a: &a,
        b: &b,
        preferred: Preference::B,
    };
    post.update(&world, 0.5, &cmp, &mut ws)?;

    // An e-stop after the first of a's two steps.
    post.update(
        &world,
        2.0,
        &Observation::EStop { traj: &a, stop: 1 },
        &mut ws,
    )?;

    let s = post.summary();
    println!(
        "entropy {:.3} nats, MAP {}, mean {}",
        s.entropy, s.map, s.mean
    );

    // Invalid input is an error that says what is wrong, and changes nothing.
    let before = post.log_weights().to_vec();
    let jump = Trajectory::new(&[0, 55], &[1])?;
    let err = post.update(&world, 1.0, &Observation::Demonstrations(&[jump]), &mut ws);
    assert_eq!(
        err,
        Err(Error::ImpossibleTransition {
            step: 0,
            from: 0,
            action: 1,
            to: 55
        })
    );
    assert_eq!(post.log_weights(), &before[..]);
    Ok(())
}
