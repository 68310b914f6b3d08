//! An independent check of a whole generated dataset: under the `free` gripper (a pure end
//! moment) an elastic-perfectly plastic strip has an exact memory (DESIGN.md, the memory
//! oracle). Re-bending is elastic up to the largest loaded angle so far, so a row whose loaded
//! angle `x_k + u_k` stays at or below every earlier one returns to `x_k`; a row that exceeds
//! them lands where a virgin strip bent once to that angle lands, and both obey Gardiner's
//! `g(a) = 4c^3/a^2 + a - 3c` to the fiber discretisation. Every row of a forward-only plan
//! (the oracle holds for one bending direction) is held to it.
use datagen::generate::run_planned_sequence;
use datagen::plan::SamplingPlan;
use fe_plant::analytic::gardiner;
use fe_plant::{BendingPlant, PlantConfig};

#[test]
fn free_gripper_dataset_follows_the_memory_oracle_row_by_row() {
    let plant = PlantConfig::default().free();
    let plan = SamplingPlan {
        reverse_fraction: 0.0,
        ..SamplingPlan::default()
    };
    let (samples, seed) = (238, 2024);
    let c = plant.gardiner_c();
    let (mut plastic, mut elastic) = (0, 0);
    for (seq, &len) in plan.sequence_lengths(samples, seed).iter().enumerate() {
        let r = run_planned_sequence(&plant, &plan, seed, seq, len);
        assert!(r.lost.is_none(), "sequence {seq}: {:?}", r.lost);
        let mut peak = 0.0f64;
        for t in &r.rows {
            let a = t.x_k + t.u_k;
            let at = format!(
                "sequence {seq} step {}: x_k {} u_k {}",
                t.step, t.x_k, t.u_k
            );
            if a > peak {
                peak = a;
                plastic += 1;
                let virgin = BendingPlant::new(plant).unwrap().bend(a).unwrap().x_after;
                assert!(
                    (t.x_next - virgin).abs() <= 1e-8,
                    "{at}: x_next {} vs a virgin bend to {a}: {virgin}",
                    t.x_next
                );
                let g = gardiner(a, c);
                assert!(
                    (t.x_next - g).abs() <= 0.01 * (a - g) + 1e-12,
                    "{at}: x_next {} vs Gardiner {g}",
                    t.x_next
                );
            } else {
                elastic += 1;
                assert!(
                    (t.x_next - t.x_k).abs() <= 1e-9,
                    "{at}: an elastic re-bend moved the strip to {}",
                    t.x_next
                );
            }
        }
    }
    assert_eq!(plastic + elastic, samples);
    // The plan's corrective and in-band bends exercise both branches (167 and 71 rows).
    assert!(
        plastic >= 120 && elastic >= 40,
        "{plastic} plastic, {elastic} elastic rows"
    );
}
