//! Every WGSL file parses and validates with naga, translates for every
//! backend, and stays inside what every backend defines (no GPU needed).

#[test]
fn every_shader_parses_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .expect("shaders/ exists")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let mut compiled: Vec<String> = fvr_gpu::shaders::ALL.iter().map(|(n, _)| n.to_string()).collect();
    compiled.sort();
    assert_eq!(
        on_disk, compiled,
        "every shaders/*.wgsl is compiled into fvr_gpu::shaders::ALL"
    );
    for (name, source) in fvr_gpu::shaders::ALL {
        let module =
            naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        let mut validator =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        validator
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        println!(
            "{name}: {} functions, {} entry points: valid",
            module.functions.len(),
            module.entry_points.len()
        );
    }
}

/// No shader takes `%` of signed integers. WGSL defines the remainder of a
/// negative `i32` (it truncates), but GLSL leaves it undefined and naga's
/// GLSL writer emits a bare `%` for integers (its writer has a TODO for
/// exactly this), so under wgpu's GL backend such a remainder is whatever
/// the driver makes of it: on Mesa's llvmpipe the finish pass's
/// `(top - r) % mv` read the wrong grid rows for the image's lower half
/// (0.79 relative RMSE). Unsigned remainders are defined everywhere.
#[test]
fn no_shader_takes_the_remainder_of_a_signed_integer() {
    let mut found = Vec::new();
    for (name, source) in fvr_gpu::shaders::ALL {
        let module = naga::front::wgsl::parse_str(source).expect("parses (see the test above)");
        let mut validator =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        let info = validator.validate(&module).expect("validates (see the test above)");
        let mut functions: Vec<(String, &naga::Function, &naga::valid::FunctionInfo)> = module
            .functions
            .iter()
            .map(|(h, f)| (f.name.clone().unwrap_or_default(), f, &info[h]))
            .collect();
        for (i, ep) in module.entry_points.iter().enumerate() {
            functions.push((ep.name.clone(), &ep.function, info.get_entry_point(i)));
        }
        let (mut remainders, mut signed) = (0, 0);
        for (fname, function, finfo) in functions {
            for (h, expr) in function.expressions.iter() {
                if let naga::Expression::Binary {
                    op: naga::BinaryOperator::Modulo,
                    left,
                    ..
                } = *expr
                {
                    remainders += 1;
                    if finfo[left].ty.inner_with(&module.types).scalar_kind() == Some(naga::ScalarKind::Sint) {
                        signed += 1;
                        let at = function.expressions.get_span(h).location(source);
                        found.push(format!("{name}:{}:{} in {fname}", at.line_number, at.line_position));
                    }
                }
            }
        }
        println!("{name}: {remainders} remainders, {signed} of a signed integer");
    }
    assert!(
        found.is_empty(),
        "`%` of a signed integer (undefined in GLSL): {found:?}"
    );
}

/// Every entry point translates into each shading language wgpu's backends
/// hand to their drivers: SPIR-V (Vulkan), GLSL 4.30 and GLSL ES 3.10 (GL),
/// HLSL shader model 5.1 and 6.0 (Direct3D 12) and MSL 2.2 (Metal), with
/// the override constants at their defaults. CI runs Vulkan and GL; this
/// is the check that the shaders reach Metal's and Direct3D's compilers at
/// all, on a machine with neither.
#[test]
fn every_entry_point_translates_for_every_backend() {
    use naga::back::{glsl, hlsl, msl, spv};
    for (name, source) in fvr_gpu::shaders::ALL {
        let module = naga::front::wgsl::parse_str(source).expect("parses (see the first test)");
        let mut validator =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        let info = validator.validate(&module).expect("validates (see the first test)");
        let mut langs = Vec::new();
        for ep in &module.entry_points {
            let stage = ep.stage;
            let at = format!("{name}, entry point {}", ep.name);
            let (module, info) = naga::back::pipeline_constants::process_overrides(
                &module,
                &info,
                Some((stage, &ep.name)),
                &Default::default(),
            )
            .unwrap_or_else(|e| panic!("{at}: overrides: {e}"));
            let spv = spv::write_vec(
                &module,
                &info,
                &spv::Options::default(),
                Some(&spv::PipelineOptions {
                    shader_stage: stage,
                    entry_point: ep.name.clone(),
                }),
            )
            .unwrap_or_else(|e| panic!("{at}: SPIR-V: {e}"));
            let mut sizes = vec![("SPIR-V", spv.len() * 4)];
            for (lang, version) in [
                ("GLSL 4.30", glsl::Version::Desktop(430)),
                ("GLSL ES 3.10", glsl::Version::new_gles(310)),
            ] {
                let mut out = String::new();
                let options = glsl::Options {
                    version,
                    ..Default::default()
                };
                let pipeline = glsl::PipelineOptions {
                    shader_stage: stage,
                    entry_point: ep.name.clone(),
                    multiview: None,
                };
                glsl::Writer::new(&mut out, &module, &info, &options, &pipeline, Default::default())
                    .and_then(|mut w| w.write())
                    .unwrap_or_else(|e| panic!("{at}: {lang}: {e}"));
                sizes.push((lang, out.len()));
            }
            for (lang, shader_model) in [
                ("HLSL SM 5.1", hlsl::ShaderModel::V5_1),
                ("HLSL SM 6.0", hlsl::ShaderModel::V6_0),
            ] {
                let mut out = String::new();
                let options = hlsl::Options {
                    shader_model,
                    ..Default::default()
                };
                let pipeline = hlsl::PipelineOptions {
                    entry_point: Some((stage, ep.name.clone())),
                };
                hlsl::Writer::new(&mut out, &options, &pipeline)
                    .write(&module, &info, None)
                    .unwrap_or_else(|e| panic!("{at}: {lang}: {e}"));
                sizes.push((lang, out.len()));
            }
            let options = msl::Options {
                lang_version: (2, 2),
                ..Default::default()
            };
            let pipeline = msl::PipelineOptions {
                entry_point: Some((stage, ep.name.clone())),
                ..Default::default()
            };
            let (out, _) =
                msl::write_string(&module, &info, &options, &pipeline).unwrap_or_else(|e| panic!("{at}: MSL 2.2: {e}"));
            sizes.push(("MSL 2.2", out.len()));
            langs.push(format!(
                "{}: {}",
                ep.name,
                sizes
                    .iter()
                    .map(|(l, n)| format!("{l} {n} B"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        println!("{name}: {}", langs.join("; "));
    }
}
