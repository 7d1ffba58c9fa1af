//! Runs each model algorithm N times on a digging pose, for instruction
//! counting: `valgrind --tool=callgrind target/release/examples/profile_dynamics fk 10000`.
use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{rnea, ExternalWrench};
use planner_core::kinematics::forward_kinematics;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::{BucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_derivatives_with_soil, rnea_with_soil, SoilContext};
use planner_core::terrain::DefaultTerrain;
use std::hint::black_box;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let which = args.get(1).map(String::as_str).unwrap_or("fk");
    let n: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10_000);
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let mut d = Data::new(&model);
    let soil = SoilModel::new(cfg.soils["soft"], SoilSmoothing::default(), 9.81).unwrap();
    let el = BucketElements::<40>::new(&cfg.machine.bucket_shape, 10).unwrap();
    let terrain = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &el,
    };
    let tip = ExternalWrench::Tip {
        force: [-3e4, 0.0, 2e4],
        moment: [0.0, 1e3, 0.0],
    };
    let qd = [0.0, -0.05, 0.01, -0.38];
    let qdd = [0.0, 0.1, -0.2, 0.4];
    let mut acc = 0.0;
    for i in 0..n {
        let s = (i % 64) as f64 / 64.0;
        let q = black_box([0.0, 0.30 + 0.05 * s, -1.45 + 0.1 * s, -0.2 - 1.5 * s]);
        acc += match which {
            "fk" => {
                forward_kinematics(&model, &mut d, &q).unwrap();
                d.tip.translation.x
            }
            "id" => rnea(&model, &mut d, &q, &qd, &qdd, &tip).unwrap()[1],
            "did" => {
                rnea_derivatives(&model, &mut d, &q, &qd, &qdd, &tip)
                    .unwrap()
                    .dtau_dq[(1, 1)]
            }
            "soil" => {
                rnea_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd)
                    .unwrap()
                    .0[1]
            }
            "dsoil" => {
                rnea_derivatives_with_soil(&model, &mut d, &ctx, &q, &qd, &qdd)
                    .unwrap()
                    .0
                    .dtau_dq[(1, 1)]
            }
            _ => panic!("fk|id|did|soil|dsoil"),
        };
    }
    println!("{which} x {n}: {acc}");
}
