#!/usr/bin/env python3
"""Splits a callgrind profile of MMLT chains (bench/mmlt_profile.sh) into
parts by each function's own instructions, inlined code counted with the
function it was inlined into; C library calls shared with the statistics
are what is left of mf_chain_run's inclusive count.
    callgrind_split.py PROFILE MUTATIONS ROUNDS"""
import re, subprocess, sys

CATS = [
    ("Embree traversal", lambda f, o: "libembree3" in o),
    ("per-round statistics", lambda f, o: re.match(r"(mf_conv_|tile_sums|merge_pairs|mf_rhat|rank_normalize|"
                                                   r"sort_ranked|sort_values|normal_quantile|rhat_of|ess_of|acov_at|"
                                                   r"split|quantile_sorted|cmp_|keep_flag|series_at|msort|qsort|sorted_with_indices|"
                                                   r"relmse_with_windows|window_mean|share_of)", f)),
    ("hit reconstruction", lambda f, o: re.match(r"(mf_bvh_intersect|mf_bvh_intersect_at|fill_triangle_hit|fill_sphere_hit|"
                                                 r"shading_attributes|init_ray|mf_surface_frame|mf_surface_material|"
                                                 r"mf_surface_frame_bumped|mf_surface_material_textured|"
                                                 r"mf_scene_triangle)$", f)),
    ("PSS bookkeeping", lambda f, o: re.match(r"(on_next_pss|on_next_n_pss|on_next_used_pss|pass_coord|read_coord|coord_at|remember|small_step|kelemen_step|exp2_neg|wrap01|mf_pss_|"
                                              r"__logf|__expf|mf_array_reserve|mf_rng)", f)),
    ("splatting", lambda f, o: re.match(r"(mf_film_splat|mf_splats_push)", f)),
    ("connection and MIS", lambda f, o: re.match(r"(connect|geometry|vertex_f|mis_weight|vertex_pdf|pdf_light|"
                                                 r"convert_density|toward|mf_bsdf_pdf|mf_bsdf_eval|mf_camera_pdf_dir|"
                                                 r"mf_camera_raster|mf_camera_importance|mf_camera_on_image|mf_light_choose|"
                                                 r"mf_light_emitted|mf_light_pmf|mf_light_pdf|mf_bvh_occluded|"
                                                 r"nextafterf|mf_ray_offset|next_float_away|err_band|on_surface|remap0|mis_power|is_delta_light|"
                                                 r"mis_connection)", f)),
    ("subpath sampling", lambda f, o: re.match(r"(random_walk|camera_subpath|light_subpath|escape_vertex|"
                                               r"paired_numbers|mf_bsdf_sample|sample_|mf_light_sample|"
                                               r"mf_camera_direction|__sincosf|mf_surface_adjoint|mf_bsdf_is_delta|"
                                               r"mf_warp)", f)),
    ("chain step (eval, target, accept)", lambda f, o: re.match(r"(mf_chain_run|mf_mlt_eval|mf_mlt_target|"
                                                                r"mf_bdpt_sample_strategy|fmaxf)", f)),
    ("shared", lambda f, o: re.match(r"(__mem|_int_|malloc|free|realloc|fmax|fmin|__ieee754|log|sqrt|exp)", f)
     or "libc.so" in o or "libm.so" in o),
]
LIBC = "memcpy, memset and other C library calls"

def main():
    path, muts, rounds = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    out = subprocess.run(["callgrind_annotate", "--threshold=100", "--auto=no", path],
                         capture_output=True, text=True).stdout
    tot = {c[0]: 0 for c in CATS}
    tot["other"] = 0
    for line in out.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+(\S+?):(\S+)(?:\s+\[(.*)\])?\s*$", line)
        if not m or m.group(2) == "PROGRAM":
            continue
        ir = int(m.group(1).replace(",", ""))
        func = m.group(3).split("'")[0]
        obj = m.group(4) or ""
        for name, test in CATS:
            if test(func, obj):
                tot[name] += ir
                break
        else:
            tot["other"] += ir
    inc = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", "--auto=no", path],
                         capture_output=True, text=True).stdout
    incl = {}
    for line in inc.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+\S+?:(\S+)", line)
        if m:
            incl.setdefault(m.group(2), int(m.group(1).replace(",", "")))
    chain = incl["mf_chain_run"]
    stats = sum(incl.get(f, 0) for f in ("mf_conv_add_batch", "mf_conv_diagnose", "mf_conv_error"))
    del tot["shared"]
    del tot["per-round statistics"]
    tot[LIBC] = chain - sum(tot.values())
    print(f"chain instructions {chain:,} = {chain / muts:.0f} per mutation; "
          f"statistics {stats:,} over {rounds} rounds = {stats / rounds / 1e6:.1f} M per round")
    print("| part | instructions per mutation | share of chain |")
    print("|---|---|---|")
    for k, v in tot.items():
        print(f"| {k} | {v / muts:.0f} | {100 * v / chain:.1f} % |")
    print(f"| total | {chain / muts:.0f} | 100 % |")

main()
