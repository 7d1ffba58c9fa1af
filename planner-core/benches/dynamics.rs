//! ns per FK, ID (tip wrench, soil wrench) and full derivatives on the
//! reference machine. `cargo bench -p planner-core --bench dynamics`.
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

use planner_core::derivatives::rnea_derivatives;
use planner_core::dynamics::{crba, rnea, ExternalWrench};
use planner_core::kinematics::forward_kinematics;
use planner_core::model::{Data, Model};
use planner_core::params::SoilSmoothing;
use planner_core::soil::{BucketElements, SoilModel};
use planner_core::soil_dynamics::{rnea_derivatives_with_soil, rnea_with_soil, SoilContext};
use planner_core::terrain::DefaultTerrain;

fn states() -> Vec<([f64; 4], [f64; 4], [f64; 4])> {
    // A digging pose family around Exp I's keypoints, varied deterministically.
    (0..64)
        .map(|i| {
            let s = i as f64 / 64.0;
            (
                [0.0, 0.30 + 0.05 * s, -1.45 + 0.1 * s, -0.2 - 1.5 * s],
                [0.0, -0.05, 0.01, -0.38],
                [0.0, 0.1 * s, -0.2, 0.4 * s],
            )
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cfg = excavator_config::Config::load_default().unwrap();
    let model = Model::new(&cfg.machine).unwrap();
    let mut data = Data::new(&model);
    let st = states();
    let tip = ExternalWrench::Tip {
        force: [-3.0e4, 0.0, 2.0e4],
        moment: [0.0, 1.5e3, 0.0],
    };
    let mut k = 0usize;
    let mut next = move || {
        k = (k + 1) % 64;
        k
    };
    c.bench_function("fk", |b| {
        b.iter(|| {
            let (q, _, _) = &st[next()];
            forward_kinematics(&model, &mut data, black_box(q)).unwrap();
            black_box(data.tip.translation)
        })
    });
    c.bench_function("id_tip_wrench", |b| {
        b.iter(|| {
            let (q, qd, qdd) = &st[next()];
            black_box(rnea(&model, &mut data, black_box(q), qd, qdd, &tip).unwrap())
        })
    });
    c.bench_function("crba", |b| {
        b.iter(|| {
            let (q, _, _) = &st[next()];
            black_box(crba(&model, &mut data, black_box(q)).unwrap())
        })
    });
    // Exp I's flat ground: the digging poses above have the bucket 0.2-0.5 m deep.
    let smoothing = SoilSmoothing::default();
    let soil = SoilModel::new(cfg.soils["soft"], smoothing, cfg.machine.gravity).unwrap();
    let elements =
        BucketElements::<40>::new(&cfg.machine.bucket_shape, smoothing.elements_per_plate).unwrap();
    let terrain = DefaultTerrain::new(&[[3.0, 0.0], [12.0, 0.0]]).unwrap();
    let ctx = SoilContext {
        soil: &soil,
        surface: &terrain,
        elements: &elements,
    };
    c.bench_function("id_soil", |b| {
        b.iter(|| {
            let (q, qd, qdd) = &st[next()];
            black_box(rnea_with_soil(&model, &mut data, &ctx, black_box(q), qd, qdd).unwrap())
        })
    });
    c.bench_function("derivatives_soil", |b| {
        b.iter(|| {
            let (q, qd, qdd) = &st[next()];
            black_box(
                rnea_derivatives_with_soil(&model, &mut data, &ctx, black_box(q), qd, qdd).unwrap(),
            )
        })
    });
    c.bench_function("derivatives_tip_wrench", |b| {
        b.iter(|| {
            let (q, qd, qdd) = &st[next()];
            black_box(rnea_derivatives(&model, &mut data, black_box(q), qd, qdd, &tip).unwrap())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
