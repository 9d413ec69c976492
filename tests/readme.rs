//! README.md's "API at a glance" block is `examples/api.rs`, word for word,
//! and it runs: the README cannot drift from code that compiles and works.

mod api {
    include!("../examples/api.rs");

    pub fn run() -> Result<(), betafit::Error> {
        main()
    }
}

#[test]
fn readme_api_block_is_examples_api_rs() {
    let readme = include_str!("../README.md");
    let section = readme
        .split("## API at a glance")
        .nth(1)
        .expect("README has an API at a glance section");
    let block = section
        .split("```rust\n")
        .nth(1)
        .and_then(|b| b.split("```\n").next())
        .expect("the section holds a rust block");
    assert_eq!(block, include_str!("../examples/api.rs"));
}

#[test]
fn readme_api_example_runs() {
    api::run().unwrap();
}
