#include "DEMContactForceProxy.h"
#include "DEMContactForce.h"
#include "openmm/OpenMMException.h"
#include "openmm/serialization/SerializationNode.h"
#include "openmm/serialization/SerializationProxy.h"
#include <memory>
#include <sstream>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

static const int proxyVersion = 2;

DEMContactForceProxy::DEMContactForceProxy() : SerializationProxy("DEMContactForce") {
}

void DEMContactForceProxy::serialize(const void* object, SerializationNode& node) const {
    node.setIntProperty("version", proxyVersion);
    const DEMContactForce& force = *reinterpret_cast<const DEMContactForce*>(object);
    node.setIntProperty("forceGroup", force.getForceGroup());
    node.setStringProperty("name", force.getName());
    node.setIntProperty("numTypes", force.getNumTypes());
    node.setIntProperty("normalLaw", force.getNormalLaw());
    node.setIntProperty("tangentialLaw", force.getTangentialLaw());
    node.setIntProperty("rollingLaw", force.getRollingLaw());
    node.setBoolProperty("includeElastic", force.getIncludeElastic());
    node.setDoubleProperty("cutoff", force.getCutoffDistance());
    SerializationNode& bodies = node.createChildNode("RotatingBodies");
    for (int b : force.getRotatingBodies())
        bodies.createChildNode("Body").setIntProperty("id", b);
    SerializationNode& pairs = node.createChildNode("Pairs");
    for (int a = 0; a < force.getNumTypes(); a++)
        for (int b = a; b < force.getNumTypes(); b++) {
            double eStar, damping, kn, mu, gammaT, muR;
            force.getPairParameters(a, b, eStar, damping, kn, mu, gammaT, muR);
            pairs.createChildNode("Pair").setIntProperty("t1", a).setIntProperty("t2", b)
                .setDoubleProperty("eStar", eStar).setDoubleProperty("damping", damping)
                .setDoubleProperty("kn", kn).setDoubleProperty("mu", mu)
                .setDoubleProperty("gammaT", gammaT).setDoubleProperty("muR", muR);
        }
    SerializationNode& particles = node.createChildNode("Particles");
    for (int i = 0; i < force.getNumParticles(); i++) {
        double radius, nx, ny, curvature, halfLength;
        int type, role, body, segment;
        force.getParticleParameters(i, radius, type, role, body, segment, nx, ny, curvature, halfLength);
        particles.createChildNode("Particle").setDoubleProperty("r", radius).setIntProperty("type", type)
            .setIntProperty("role", role).setIntProperty("body", body).setIntProperty("segment", segment)
            .setDoubleProperty("nx", nx).setDoubleProperty("ny", ny).setDoubleProperty("curvature", curvature)
            .setDoubleProperty("halfLength", halfLength);
    }
}

void* DEMContactForceProxy::deserialize(const SerializationNode& node) const {
    int version = node.getIntProperty("version");
    if (version != proxyVersion)
        throw OpenMMException("DEMContactForce XML: version = " + to_string(version) +
                              " is not supported (this plugin reads version " + to_string(proxyVersion) + ")");
    unique_ptr<DEMContactForce> force(new DEMContactForce(node.getIntProperty("numTypes")));
    force->setForceGroup(node.getIntProperty("forceGroup", 0));
    force->setName(node.getStringProperty("name", force->getName()));
    force->setNormalLaw(node.getIntProperty("normalLaw"));
    force->setTangentialLaw(node.getIntProperty("tangentialLaw"));
    force->setRollingLaw(node.getIntProperty("rollingLaw"));
    force->setIncludeElastic(node.getBoolProperty("includeElastic"));
    force->setCutoffDistance(node.getDoubleProperty("cutoff"));
    for (const SerializationNode& b : node.getChildNode("RotatingBodies").getChildren())
        force->setBodyRotates(b.getIntProperty("id"), true);
    for (const SerializationNode& p : node.getChildNode("Pairs").getChildren())
        force->setPairParameters(p.getIntProperty("t1"), p.getIntProperty("t2"), p.getDoubleProperty("eStar"),
                                 p.getDoubleProperty("damping"), p.getDoubleProperty("kn"), p.getDoubleProperty("mu"),
                                 p.getDoubleProperty("gammaT"), p.getDoubleProperty("muR"));
    for (const SerializationNode& p : node.getChildNode("Particles").getChildren())
        force->addParticle(p.getDoubleProperty("r"), p.getIntProperty("type"), p.getIntProperty("role"),
                           p.getIntProperty("body"), p.getIntProperty("segment"), p.getDoubleProperty("nx"),
                           p.getDoubleProperty("ny"), p.getDoubleProperty("curvature"),
                           p.getDoubleProperty("halfLength"));
    return force.release();
}
