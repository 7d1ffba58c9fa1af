//! Prints the size in bytes of planner-core's fixed-size types:
//! `cargo run -p planner-core --example sizes`.
use core::mem::size_of;

fn main() {
    use planner_core::{model, soil, terrain, trajectory};
    println!("Model               {:6} bytes", size_of::<model::Model>());
    println!("Data                {:6} bytes", size_of::<model::Data>());
    println!(
        "Trajectory          {:6} bytes",
        size_of::<trajectory::Trajectory>()
    );
    println!(
        "StateDerivatives    {:6} bytes",
        size_of::<trajectory::StateDerivatives>()
    );
    println!(
        "BucketElements<40>  {:6} bytes",
        size_of::<soil::BucketElements<40>>()
    );
    println!(
        "DefaultTerrain      {:6} bytes",
        size_of::<terrain::DefaultTerrain>()
    );
}
