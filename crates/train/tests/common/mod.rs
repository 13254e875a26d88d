//! Fixtures shared by the training tests.

use std::path::Path;

use monoba_kitti::splits::SplitList;

/// Writes the velodyne ground truth of `world`'s test split (`splits/test_files.txt`) to
/// `out` (`.npz`, as `monoba export-gt`) and returns the split.
pub fn export_test_gt(world: &Path, out: &Path) -> SplitList {
    let split = SplitList::read(&world.join("splits/test_files.txt")).unwrap();
    let maps = monoba_kitti::gt_depth::export_split(
        world,
        &split,
        monoba_kitti::gt_depth::GtSource::Velodyne,
        &Default::default(),
        &|| {},
    )
    .unwrap();
    monoba_eval::arrays::write_gt_npz(out, &maps).unwrap();
    split
}
