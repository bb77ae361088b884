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
// the arc of a boundary particle (DEMContactForce::setBoundaryArc), in its argument order
static const char* const ArcFields[9] = {"curvature", "startT", "startH", "startC", "startS",
                                         "endT", "endH", "endC", "endS"};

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
        double radius, nx, ny;
        int type, role, body, segment;
        force.getParticleParameters(i, radius, type, role, body, segment, nx, ny);
        SerializationNode& particle = particles.createChildNode("Particle");
        particle.setDoubleProperty("r", radius).setIntProperty("type", type).setIntProperty("role", role).setIntProperty("body", body).setIntProperty("segment", segment)
            .setDoubleProperty("nx", nx).setDoubleProperty("ny", ny);
        if (role == DEMContactForce::Boundary) {
            double a[9];
            force.getBoundaryArc(i, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8]);
            SerializationNode& arc = particle.createChildNode("Arc");
            for (int k = 0; k < 9; k++)
                arc.setDoubleProperty(ArcFields[k], a[k]);
        }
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
    for (const SerializationNode& p : node.getChildNode("Particles").getChildren()) {
        const int index = force->addParticle(p.getDoubleProperty("r"), p.getIntProperty("type"),
                                             p.getIntProperty("role"), p.getIntProperty("body"),
                                             p.getIntProperty("segment"), p.getDoubleProperty("nx"),
                                             p.getDoubleProperty("ny"));
        if (p.getIntProperty("role") == DEMContactForce::Boundary) {
            const SerializationNode& arc = p.getChildNode("Arc");
            double a[9];
            for (int k = 0; k < 9; k++)
                a[k] = arc.getDoubleProperty(ArcFields[k]);
            force->setBoundaryArc(index, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8]);
        }
    }
    return force.release();
}
