use harness_core::route_paths::SdcPaths;
use harness_scenarios::{SourceContext, build_source};
fn main() {
    let ctx = SourceContext {
        seed: 2024,
        suite_dir: ".".into(),
        data_root: None,
    };
    let src = build_source("procedural", Some(400), &serde_json::Value::Null, &ctx).unwrap();
    for i in std::env::args().skip(1).map(|a| a.parse::<u64>().unwrap()) {
        let s = src.scene(i).unwrap();
        let p = SdcPaths::new(&s);
        println!("scene {i} {} tags {:?}", s.id, s.tags);
        for path in p.paths() {
            println!(
                "  path lanes {:?} on_route {} pts {} len {:.1}",
                path.lanes,
                path.on_route,
                path.points.len(),
                path.arc_length.last().unwrap()
            );
        }
        let log = &s.log;
        for t in 0..log.num_steps {
            if !log.is_valid(s.sdc, t) {
                continue;
            }
            let k = log.idx(s.sdc, t);
            let st = p.step([log.x[k], log.y[k]]);
            if st.wrongway.unwrap_or(0.0) > 0.0 {
                println!(
                    "  t {t} xy ({:.1},{:.1}) yaw {:.2} ww {:?} off {:?}",
                    log.x[k], log.y[k], log.yaw[k], st.wrongway, st.off_route
                );
            }
        }
        for m in s.map.iter().filter(|m| m.kind.is_lane()) {
            println!(
                "  lane {} n {} from ({:.1},{:.1}) to ({:.1},{:.1}) exits {:?} L{:?} R{:?}",
                m.id,
                m.points.len(),
                m.points[0][0],
                m.points[0][1],
                m.points.last().unwrap()[0],
                m.points.last().unwrap()[1],
                m.exit_lanes,
                m.left_neighbors,
                m.right_neighbors
            );
        }
        let k0 = log.idx(s.sdc, 0);
        println!("  start ({:.1},{:.1}) yaw {:.2}", log.x[k0], log.y[k0], log.yaw[k0]);
    }
}
