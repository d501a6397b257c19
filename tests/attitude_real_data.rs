//! The default filter on the bundled real recording (BROAD trial 06, CC BY 4.0, see tests/data): f32 against
//! f64, and the accuracy against the optical reference compared with the thesis's filter on the same samples.

use liefuse::attitude::metrics::{orientation_error, RmsAccumulator};
use liefuse::attitude::{AttitudeConfig, AttitudeFilter};
use liefuse::imu::{parse_seconds_as_ns, ImuSample};
use liefuse::nalgebra::{Quaternion, UnitQuaternion, Vector3};

struct Row {
    /// The time of the sample, ns, from the decimal text.
    t_ns: i64,
    gyr: Vector3<f64>,
    acc: Vector3<f64>,
    mag: Vector3<f64>,
    reference: Option<UnitQuaternion<f64>>,
    moving: bool,
}

fn excerpt() -> Vec<Row> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/broad_06_fast_rotation_excerpt.csv");
    let mut reader = csv::ReaderBuilder::new().comment(Some(b'#')).from_path(path).unwrap();
    let mut rows = Vec::new();
    for record in reader.records() {
        let record = record.unwrap();
        let v: Vec<f64> = record.iter().map(|x| x.parse().unwrap()).collect();
        let t_ns = parse_seconds_as_ns(&record[0]).unwrap();
        let q = Quaternion::new(v[10], v[11], v[12], v[13]);
        rows.push(Row {
            t_ns,
            gyr: Vector3::new(v[1], v[2], v[3]),
            acc: Vector3::new(v[4], v[5], v[6]),
            mag: Vector3::new(v[7], v[8], v[9]),
            reference: q.coords.iter().all(|x| x.is_finite()).then(|| UnitQuaternion::new_normalize(q)),
            moving: v[14] == 1.0,
        });
    }
    assert!(rows.len() > 10_000);
    rows
}

fn total_rmse_deg(config: AttitudeConfig<f64>, rows: &[Row]) -> f64 {
    let mut filter = AttitudeFilter::new(config).unwrap();
    let mut rms = RmsAccumulator::default();
    for r in rows {
        let s = ImuSample { t_ns: r.t_ns, gyr_body_rps: r.gyr, acc_body_mps2: r.acc };
        filter.step(&s, Some(&r.mag)).unwrap();
        if let (true, Some(q_ref)) = (r.moving, r.reference) {
            rms.add(&orientation_error(&filter.world_from_body().unwrap(), &q_ref));
        }
    }
    rms.rms().unwrap().total_rad.to_degrees()
}

#[test]
fn f32_stays_within_a_tenth_of_a_degree_of_f64_on_real_data() {
    let rows = excerpt();
    let mut f64_filter = AttitudeFilter::<f64>::new(AttitudeConfig::default()).unwrap();
    let mut f32_filter = AttitudeFilter::<f32>::new(AttitudeConfig::default()).unwrap();
    let mut worst: f64 = 0.0;
    for r in &rows {
        let s = ImuSample { t_ns: r.t_ns, gyr_body_rps: r.gyr, acc_body_mps2: r.acc };
        let s32 = ImuSample { t_ns: r.t_ns, gyr_body_rps: r.gyr.cast::<f32>(), acc_body_mps2: r.acc.cast::<f32>() };
        f64_filter.step(&s, Some(&r.mag)).unwrap();
        f32_filter.step(&s32, Some(&r.mag.cast::<f32>())).unwrap();
        let q32 = f32_filter.world_from_body().unwrap().cast::<f64>();
        worst = worst.max(q32.angle_to(&f64_filter.world_from_body().unwrap()));
    }
    println!("worst f32-f64 difference over {} samples: {:.4}°", rows.len(), worst.to_degrees());
    assert!(worst.to_degrees() < 0.1);
}

#[test]
fn the_default_filter_is_more_accurate_than_the_thesis_filter_on_real_data() {
    let rows = excerpt();
    let default = total_rmse_deg(AttitudeConfig::default(), &rows);
    let thesis = total_rmse_deg(AttitudeConfig::thesis(), &rows);
    println!("BROAD trial 06 excerpt, total RMSE: default {default:.2}°, thesis configuration {thesis:.2}°");
    assert!(default < thesis);
}
