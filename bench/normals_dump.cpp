// normals_dump: every estimator (every option variant) on random full, sparse and dropout grids,
// written raw with its stats. Uses only API that every version of core/ has: build it against two
// checkouts and cmp the files to show a change leaves every normal bit-identical (docs/PERFORMANCE.md).
#include <cmath>
#include <cstdio>
#include "isostream/fields.hpp"
#include "isostream/marching_cubes.hpp"
#include "isostream/normals.hpp"
#include "isostream/random.hpp"
#include "isostream/sparse.hpp"
using namespace isostream;
int main(int argc, char** argv) {
  if (argc != 2) { std::fprintf(stderr, "usage: isostream-normals-dump OUT_FILE\n"); return 2; }
  FILE* f = std::fopen(argv[1], "wb");
  if (!f) { std::perror(argv[1]); return 1; }
  std::size_t total = 0;
  for (int s = 0; s < 12; ++s) {
    Grid full = sample_field(s % 3 == 0 ? Field::MarschnerLobb : s % 3 == 1 ? Field::Flower : Field::SixPeaks, 40 + s);
    Grid g; Classes c;
    if (s % 3 == 0) { g = full; c = classify(g, 0); }
    else if (s % 3 == 1) { SparseGrid sp = sparse_convert(full, 0); g = sp.grid; c = sp.classes; }
    else { SparseGrid sp = dropout_d1(full, 0, 0.1, s); g = sp.grid; c = sp.classes; }
    Mesh m = extract(g, c, 0, 1);
    for (Estimator e : kEstimators)
      for (int variant = 0; variant < 4; ++variant) {
        NormalOptions o; o.method = e;
        o.central_one_sided = variant & 1;
        o.tet_tie = variant & 2 ? TetTie::Average : TetTie::Nearest;
        o.lsn_face_rule = variant & 2 ? LsnFaceRule::Asymptotic : LsnFaceRule::IsolateAbove;
        o.tet_derivative = variant == 3 ? TetDerivative::Eq8 : TetDerivative::Exact;
        NormalStats st;
        estimate_mesh_normals(g, c, 0, m, o, 2, &st);
        std::fwrite(m.normals.data(), sizeof(Vec3f), m.normals.size(), f);
        std::fwrite(&st, sizeof st, 1, f);
        total += m.normals.size();
      }
  }
  std::fclose(f);
  std::printf("%zu estimates\n", total);
}
