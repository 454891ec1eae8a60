<?xml version="1.0" encoding="utf-8"?>
<!-- The solid glass cube corner of docs/conventions.md, for mi.load_file.
     Parameters: to_world (16 numbers: translate(t) R scale(l), row-major), n (glass index),
     sensor_to_world (16 numbers, see cornersim.scene.sensor_to_world), width, height, spp.
     Load with mi.load_file(path, optimize=False, ...) so the two meshes are not merged.
     The meshes are the unit (l = 1) body-frame faces; their normals point out of the glass.
     Uncoated back faces (TIR); for a metal, replace the back faces' BSDF with
     <bsdf type="twosided"><bsdf type="conductor"> eta and k divided by n </bsdf></bsdf>. -->
<scene version="3.0.0">
    <default name="to_world" value="1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"/>
    <default name="sensor_to_world" value="-10.24 0 0 0 0 10.24 0 0 0 0 -1 40 0 0 0 1"/>
    <default name="n" value="1.51"/>
    <default name="width" value="1024"/>
    <default name="height" value="1024"/>
    <default name="spp" value="1"/>

    <shape type="obj" id="cube_entrance">
        <string name="filename" value="cube_corner_entrance.obj"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world"><matrix value="$to_world"/></transform>
        <bsdf type="dielectric"><float name="int_ior" value="$n"/><float name="ext_ior" value="1.0"/></bsdf>
    </shape>
    <shape type="obj" id="cube_back">
        <string name="filename" value="cube_corner_back.obj"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world"><matrix value="$to_world"/></transform>
        <bsdf type="dielectric"><float name="int_ior" value="$n"/><float name="ext_ior" value="1.0"/></bsdf>
    </shape>
    <sensor type="orthographic">
        <transform name="to_world"><matrix value="$sensor_to_world"/></transform>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="1000"/>
        <film type="hdrfilm">
            <integer name="width" value="$width"/>
            <integer name="height" value="$height"/>
            <string name="pixel_format" value="luminance"/>
            <rfilter type="box"/>
        </film>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
    </sensor>
</scene>
