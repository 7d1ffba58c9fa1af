//! Building the reachability map and searching for an initial trajectory
//! allocate nothing on the heap.
use excavator_tests::alloc::{allocations_in, Counting};
use planner_core::constraints::{Problem, Settings};
use planner_core::init::{search, DefaultReachabilityMap, InitSettings};
use planner_core::linkage::Linkage;
use planner_core::model::Model;
use planner_core::params::SoilSmoothing;
use planner_core::soil::bucket_soil;
use planner_core::terrain::DefaultTerrain;

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn map_and_search_allocate_nothing() {
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let linkage = Linkage::new(&cfg.machine.hydraulics);
    let scenarios: Vec<_> = ["slope_bank_15deg", "trench_near_edge"]
        .iter()
        .map(|n| cfg.scenario(n).unwrap().params)
        .collect();
    let mut bad = scenarios[0].clone();
    bad.constraints.dig_zone_r = [20.0, 25.0];
    // Flat ground with the dig zone 0.6 m further out than Exp I's: only
    // the least-oil lift reaches the lift cone from its exits.
    let mut far = cfg.scenario("exp1_constraint_satisfaction").unwrap().params;
    far.constraints.dig_zone_r = [6.2, 8.7];
    let mut found = 0;
    let n = allocations_in(|| {
        let map = DefaultReachabilityMap::build(&model);
        for sc in scenarios.iter().chain([&bad, &far]) {
            let (soil, elements) =
                bucket_soil(&cfg.machine, sc.soil, SoilSmoothing::default()).unwrap();
            let terrain = DefaultTerrain::new(&sc.terrain).unwrap();
            let problem = Problem {
                model: &model,
                scenario: sc,
                surface: &terrain,
                soil: &soil,
                elements: &elements,
                linkage: &linkage,
                settings: Settings::default(),
            };
            if search(&problem, &map, &InitSettings::default()).is_ok() {
                found += 1;
            }
        }
    });
    assert_eq!(found, 3);
    assert_eq!(n, 0, "{n} heap allocations");
}
