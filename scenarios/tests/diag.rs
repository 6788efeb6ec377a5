//! Diagnostics printed on demand (`cargo test --test diag -- --ignored --nocapture`).
use harness_core::geometry::boxes_overlap;
use harness_scenarios::{FamilyWeights, ProceduralParams, generate_scene};

#[test]
#[ignore]
fn print_overlaps() {
    for (k, fam) in ["straight", "curved", "merge", "intersection"].iter().enumerate() {
        let mut p = ProceduralParams::default();
        let mut w = [0.0; 4];
        w[k] = 1.0;
        p.families = FamilyWeights { straight: w[0], curved: w[1], merge: w[2], intersection: w[3] };
        for i in 0..400 {
            let s = generate_scene(&p, 21, i);
            'o: for t in 0..s.num_steps() {
                for a in 0..s.num_objects() {
                    for b in a + 1..s.num_objects() {
                        if s.log.is_valid(a, t) && s.log.is_valid(b, t) && boxes_overlap(&s.log_box(a, t), &s.log_box(b, t)) {
                            let (sa, sb) = (s.log.state(a, t), s.log.state(b, t));
                            println!("{fam} {} t={t} objs {a}({:.1}m/s L{:.1}) {b}({:.1}m/s L{:.1}) sdc={} tags={:?}", s.id, sa.speed(), s.objects[a].length, sb.speed(), s.objects[b].length, s.sdc, s.tags);
                            break 'o;
                        }
                    }
                }
            }
            if s.route.len() < 121 { println!("{fam} {} short route {} sdc={} tags={:?}", s.id, s.route.len(), s.sdc, s.tags); }
        }
    }
}

#[test]
#[ignore]
fn print_pair() {
    let fam: usize = std::env::var("FAM").unwrap().parse().unwrap();
    let idx: u64 = std::env::var("IDX").unwrap().parse().unwrap();
    let a: usize = std::env::var("A").unwrap().parse().unwrap();
    let b: usize = std::env::var("B").unwrap().parse().unwrap();
    let mut p = ProceduralParams::default();
    let mut w = [0.0; 4];
    w[fam] = 1.0;
    p.families = FamilyWeights { straight: w[0], curved: w[1], merge: w[2], intersection: w[3] };
    let s = generate_scene(&p, 21, idx);
    let y0 = s.log.state(s.sdc, 0).yaw;
    let (sn, cs) = y0.sin_cos();
    for t in 0..s.num_steps() {
        let f = |o: usize| { let st = s.log.state(o, t); (st.x * cs + st.y * sn, -st.x * sn + st.y * cs, st.speed(), st.yaw - y0) };
        let (ax, ay, av, ayaw) = f(a);
        let (bx, by, bv, byaw) = f(b);
        println!("t={t:2} A {ax:8.2} {ay:7.2} v{av:5.2} yaw{ayaw:+.3} | B {bx:8.2} {by:7.2} v{bv:5.2} yaw{byaw:+.3} ov={}", boxes_overlap(&s.log_box(a, t), &s.log_box(b, t)));
    }
}
