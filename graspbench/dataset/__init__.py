"""Training samples (Schmidt et al. 2018, §III-C) and the on-disk dataset: shards, manifest, reader.

One sample of object o, sample index k (all arrays in the camera frame of `graspbench.render`: x right,
y down, z forward, m):

1. its random stream: `sample_rng(seed, o, k)` = `default_rng(SeedSequence(seed, spawn_key=(object_key(o), k)))`,
   the k-th grandchild of `SeedSequence(seed)` — nothing else is drawn from, so a sample does not depend
   on which process made it, or in what order;
2.–3. its view (`graspbench.views.draw_view`, the one function evaluation draws its views with too):
2. the object pose T_cam_obj: a rotation uniform on SO(3) (a normalised 4-D Gaussian quaternion) about
   the centre of the mesh's bounding box; that centre at depth z uniform in
   [distance − distance_spread, distance + distance_spread] (0.42 ± 0.05 m: the paper's "distance
   variance of 5 cm" read as a uniform range — a bounded, symmetric spread that keeps every sample near
   the distance Z-compensation normalises to); lateral offset ("in_view", the default) uniform over the
   offsets that keep the projection of the whole mesh (its convex hull vertices, an exact test) at least
   `margin_px` inside the image — a draw where no offset fits is redrawn ("no_fit");
3. the depth image (`graspbench.render.DepthRenderer`, then `[dataset.noise]` when enabled); a draw whose image has fewer
   than `min_pixels` object pixels ("empty") or whose object touches the image border ("border") is
   redrawn and counted, never stored;
4. every grasp of the object's database moved into the camera frame, T_cam_gcp_i = T_cam_obj · T_obj_gcp_i,
   and Θ_best = argmin_i ‖p_i − p_Φ‖/θ + axisAngle(R_i, R_Φ)/ω (θ = 0.04 m, ω = π/16; ties: lowest i);
5. the label: Θ_best as (x, y, z, roll, pitch, yaw) with R = Rz(yaw)·Ry(pitch)·Rx(roll) and as a 4×4.

On disk (`data_dir()/datasets/<task>-<dataset hash[:12]>/`, see docs/dataset.md):

    manifest.json                      format, task and dataset hashes, config, camera, grasp databases,
                                       per-object counts, one entry per shard (file, samples, sha256, redraws,
                                       object_depth sums), "object_depth": the images' mean object-pixel depth
                                       and its spread (graspbench.training_depth; Z-compensation's target)
    shards/<object>-<index:04d>.npz    samples [index·shard_size, (index+1)·shard_size) of one object

A shard is a deterministic function of (dataset config, object, shard index): byte-identical for any
number of workers (fixed zip timestamps, sorted entries). Shard arrays (n samples, H×W pixels):

    depth          (n, H, W) uint16   depth along the optical axis in units of 0.1 mm (DEPTH_UNIT); 0 = background
    label          (n, 6) float64     GCP (x, y, z) m and (roll, pitch, yaw) rad, camera frame
    label_pose     (n, 4, 4) float64  T_cam_gcp of the selected grasp
    object_pose    (n, 4, 4) float64  T_cam_obj (object frame → camera frame)
    grasp_index    (n,) int32         row of the selected grasp in the object's grasp database
    penalty        (n,) float64       its selection penalty
    distance       (n,) float64       depth of the object's bounding-box centre, m
    object_pixels  (n,) int32         pixels with depth > 0
    sample_index   (n,) int64         k
    spawn_key      (n, 2) int64       (object_key(o), k): the sample's stream is SeedSequence(seed, spawn_key)
    redraws        (n, 3) int32       draws rejected before this sample, per REDRAW_REASONS
    seed, shard_index, format_version  () int64;  object  () str
    dataset_hash, grasp_db_sha256      () str: the configuration and the grasp database it was made from (the
                                       database's content hash, `GraspDatabase.content_sha256`: its grasps and
                                       configuration, never its timing, so shards are the same bytes however
                                       and wherever the database was planned)
    payload_sha256                     () str: SHA-256 over all other entries

Modules by stage: `base` (locations, seeds, DatasetError), `labels` (grasp selection, labels),
`sampling` (SampleConfig, ObjectSampler), `shards` (encoding, reading one shard), `build`
(build_dataset, the manifest), `reader` (Dataset, verify_dataset, dataset_info), `draw` (draw_sample).
Every name is re-exported here: `from graspbench.dataset import X` works for all of them.
"""

from graspbench.dataset.base import DatasetError, dataset_dir, object_key, sample_rng
from graspbench.dataset.labels import grasp_penalties, label_of, rotation_angles, select_grasp
from graspbench.dataset.sampling import ObjectSampler, Sample, SampleConfig, phi_pose
from graspbench.dataset.shards import (DEPTH_UNIT, FORMAT_VERSION, dequantize_depth, file_sha256, npz_bytes,
                                       payload_digest, quantize_depth, read_shard, shard_arrays, shard_name)
from graspbench.dataset.reader import MANIFEST, Batch, Dataset, VerifyReport, dataset_info, read_manifest, verify_dataset
from graspbench.dataset.build import (BuildProgress, BuildResult, _grasp_databases, build_dataset, generate_shard,
                                      write_shard)
from graspbench.dataset.draw import draw_sample
from graspbench.views import (REDRAW_REASONS, ObjectGeometry, add_depth_sums, border_touched,  # noqa: F401
                              depth_sums, depth_summary, draw_view, lateral_interval, object_depth_mean,
                              random_rotation, sample_object_pose)

__all__ = [
    "DatasetError", "dataset_dir", "object_key", "sample_rng", "grasp_penalties", "label_of", "rotation_angles",
    "select_grasp", "ObjectSampler", "Sample", "SampleConfig", "phi_pose", "DEPTH_UNIT", "FORMAT_VERSION",
    "dequantize_depth", "file_sha256", "npz_bytes", "payload_digest", "quantize_depth", "read_shard", "shard_arrays",
    "shard_name", "MANIFEST", "Batch", "Dataset", "VerifyReport", "dataset_info", "read_manifest", "verify_dataset",
    "BuildProgress", "BuildResult", "build_dataset", "generate_shard", "write_shard", "draw_sample",
    "REDRAW_REASONS", "ObjectGeometry", "add_depth_sums", "border_touched", "depth_sums", "depth_summary",
    "draw_view", "lateral_interval", "object_depth_mean", "random_rotation", "sample_object_pose",
]
