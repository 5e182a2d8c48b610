// volume_study.hpp: the streaming-setting measurement (streaming.hpp) on any
// volume files: `isostream eval --volume FILE`. The dropouts issue's
// numbers (surface and crossings kept, displacement, auto's RMS angle to
// complete-data CD, the prediction floor) for a user's own volumes, not
// only the shared ones run_all knows by name.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "isostream/eval/experiments.hpp"
#include "isostream/missing.hpp"

namespace isostream::eval {

struct VolumeStudyConfig {
  std::vector<std::string> files;              // any format load_volume reads
  std::vector<float> isovalues;                // empty: three per volume (volume_study_isovalues)
  std::vector<double> dropouts = {0.01, 0.05, 0.1, 0.2};  // D2 probabilities
  std::uint64_t seed = 7;
  MissingPolicy missing = MissingPolicy::Estimate;  // compared with holes
  bool oracle = true;                           // the prediction floor (costs a fit per case)
  bool pictures = true;                         // one picture row per volume
  bool timeline = true;                         // streaming over time (timeline.hpp) at the middle isovalue
  int jobs = 2;
  std::string out_dir = "eval-out";
};

// Three isovalues inside the volume's non-background values: the 2nd, 3rd and
// 4th of five spread from its 5th to its 95th percentile (isovalues_for),
// rounded when every sample is an integer.
std::vector<float> volume_study_isovalues(const Grid& g);

// The name a file's rows carry: its name without directories and volume
// extensions (.nhdr, .nrrd, .nii[.gz], .mha, .mhd, .raw[.gz]).
std::string volume_study_name(const std::string& file);

// Every (volume, isovalue, p) case on `jobs` threads; writes
// out_dir/results.tsv and out_dir/RESULTS.md (the streaming tables, and the
// pictures when asked) and returns the rows. A file that cannot be read
// throws its VolumeError before anything runs.
Results run_volume_study(const VolumeStudyConfig& cfg);

}  // namespace isostream::eval
