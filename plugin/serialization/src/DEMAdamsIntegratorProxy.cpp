#include "DEMAdamsIntegratorProxy.h"
#include "DEMAdamsIntegrator.h"
#include "openmm/OpenMMException.h"
#include "openmm/serialization/SerializationNode.h"
#include <memory>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

// Version 2: each Body carries its ramp (ms); version 1 files (no ramp) still load, with ramp 0.
static const int proxyVersion = 2;

DEMAdamsIntegratorProxy::DEMAdamsIntegratorProxy() : SerializationProxy("DEMAdamsIntegrator") {
}

void DEMAdamsIntegratorProxy::serialize(const void* object, SerializationNode& node) const {
    node.setIntProperty("version", proxyVersion);
    const DEMAdamsIntegrator& integrator = *reinterpret_cast<const DEMAdamsIntegrator*>(object);
    double gx, gy;
    integrator.getGravity(gx, gy);
    node.setDoubleProperty("stepSize", integrator.getStepSize());
    node.setIntProperty("integrationForceGroups", integrator.getIntegrationForceGroups());
    node.setIntProperty("scheme", integrator.getScheme());
    node.setDoubleProperty("startTime", integrator.getStartTime());
    node.setDoubleProperty("gx", gx).setDoubleProperty("gy", gy);
    node.setBoolProperty("rotation", integrator.getRotation());
    node.setStringProperty("sampleTimeParameter", integrator.getSampleTimeParameter());
    SerializationNode& bodies = node.createChildNode("Bodies");
    for (int b = 0; b < integrator.getNumBodies(); b++) {
        const DEMAdamsIntegrator::Body& body = integrator.getBody(b);
        SerializationNode& n = bodies.createChildNode("Body");
        n.setDoubleProperty("cx", body.cx).setDoubleProperty("cy", body.cy);
        n.setStringProperty("angleParameter", body.angleParameter);
        n.setDoubleProperty("ramp", body.ramp);
        for (const DEMAdamsIntegrator::TranslationHarmonic& h : body.translation)
            n.createChildNode("Translation").setDoubleProperty("ax", h.ax).setDoubleProperty("ay", h.ay)
                .setDoubleProperty("omega", h.omega).setDoubleProperty("px", h.px).setDoubleProperty("py", h.py)
                .setDoubleProperty("dx0", h.dx0).setDoubleProperty("dy0", h.dy0);
        for (const DEMAdamsIntegrator::RotationHarmonic& h : body.rotation)
            n.createChildNode("Rotation").setDoubleProperty("amplitude", h.amplitude)
                .setDoubleProperty("omega", h.omega).setDoubleProperty("phase", h.phase)
                .setDoubleProperty("theta0", h.theta0);
    }
    SerializationNode& particles = node.createChildNode("Particles");
    for (int i = 0; i < integrator.getNumParticles(); i++) {
        bool boundary;
        int body;
        double rx, ry, mass, inertia, dragLinear, dragAngular;
        integrator.getParticleParameters(i, boundary, body, rx, ry, mass, inertia, dragLinear, dragAngular);
        particles.createChildNode("Particle").setBoolProperty("boundary", boundary).setIntProperty("body", body)
            .setDoubleProperty("rx", rx).setDoubleProperty("ry", ry).setDoubleProperty("mass", mass)
            .setDoubleProperty("inertia", inertia).setDoubleProperty("dragLinear", dragLinear)
            .setDoubleProperty("dragAngular", dragAngular);
    }
}

void* DEMAdamsIntegratorProxy::deserialize(const SerializationNode& node) const {
    const int version = node.getIntProperty("version");
    if (version < 1 || version > proxyVersion)
        throw OpenMMException("Unsupported version number");
    unique_ptr<DEMAdamsIntegrator> integrator(new DEMAdamsIntegrator(node.getDoubleProperty("stepSize"),
        (DEMAdamsIntegrator::Scheme) node.getIntProperty("scheme"), node.getDoubleProperty("startTime")));
    integrator->setIntegrationForceGroups(node.getIntProperty("integrationForceGroups"));
    integrator->setGravity(node.getDoubleProperty("gx"), node.getDoubleProperty("gy"));
    integrator->setRotation(node.getBoolProperty("rotation"));
    integrator->setSampleTimeParameter(node.getStringProperty("sampleTimeParameter"));
    for (const SerializationNode& n : node.getChildNode("Bodies").getChildren()) {
        int b = integrator->addBody(n.getDoubleProperty("cx"), n.getDoubleProperty("cy"));
        integrator->setBodyAngleParameter(b, n.getStringProperty("angleParameter"));
        if (version >= 2)
            integrator->setBodyRamp(b, n.getDoubleProperty("ramp"));
        for (const SerializationNode& h : n.getChildren()) {
            if (h.getName() == "Translation")
                integrator->addTranslationHarmonic(b, h.getDoubleProperty("ax"), h.getDoubleProperty("ay"),
                    h.getDoubleProperty("omega"), h.getDoubleProperty("px"), h.getDoubleProperty("py"),
                    h.getDoubleProperty("dx0"), h.getDoubleProperty("dy0"));
            else
                integrator->addRotationHarmonic(b, h.getDoubleProperty("amplitude"), h.getDoubleProperty("omega"),
                    h.getDoubleProperty("phase"), h.getDoubleProperty("theta0"));
        }
    }
    for (const SerializationNode& p : node.getChildNode("Particles").getChildren())
        integrator->addParticle(p.getBoolProperty("boundary"), p.getIntProperty("body"), p.getDoubleProperty("rx"),
            p.getDoubleProperty("ry"), p.getDoubleProperty("mass"), p.getDoubleProperty("inertia"),
            p.getDoubleProperty("dragLinear"), p.getDoubleProperty("dragAngular"));
    return integrator.release();
}
