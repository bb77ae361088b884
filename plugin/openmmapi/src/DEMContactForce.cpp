#include "DEMContactForce.h"
#include "internal/DEMContactForceImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/AssertionUtilities.h"
#include <algorithm>
#include <cmath>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

DEMContactForce::DEMContactForce(int numTypes)
    : numTypes(numTypes), normalLaw(HertzKuwabaraKono), tangentialLaw(Coulomb), rollingLaw(RollingNone),
      includeElastic(true), cutoff(1.0) {
    if (numTypes < 1)
        throw OpenMMException("DEMContactForce: numTypes = " + to_string(numTypes) + "; it must be at least 1");
    pairs.resize(numTypes * numTypes, PairInfo{0.0, 0.0, 0.0, 0.0, 0.0, 0.0});
}

void DEMContactForce::checkType(int type, const char* name) const {
    if (type < 0 || type >= numTypes)
        throw OpenMMException(string("DEMContactForce: ") + name + " = " + to_string(type) +
                              " is out of range; types are 0.." + to_string(numTypes - 1) +
                              " (raise numTypes in the constructor)");
}

static void checkParticle(double radius, int role, double nx, double ny, double curvature, double halfLength) {
    if (!(radius > 0.0))
        throw OpenMMException("DEMContactForce: particle radius = " + to_string(radius) + " mm; it must be > 0");
    if (role != DEMContactForce::Medium && role != DEMContactForce::Boundary)
        throw OpenMMException("DEMContactForce: particle role = " + to_string(role) +
                              "; use DEMContactForce.Medium (0) or DEMContactForce.Boundary (1)");
    if (role == DEMContactForce::Boundary && fabs(sqrt(nx * nx + ny * ny) - 1.0) > 1e-6)
        throw OpenMMException("DEMContactForce: boundary normal (" + to_string(nx) + ", " + to_string(ny) +
                              ") is not a unit vector; normalise it");
    if (role == DEMContactForce::Boundary && !(halfLength > 0.0 && std::isfinite(curvature)))
        throw OpenMMException("DEMContactForce: boundary arc half-length = " + to_string(halfLength) +
                              " mm, curvature = " + to_string(curvature) +
                              " 1/mm; give a half-length > 0 and a finite curvature");
}

int DEMContactForce::addParticle(double radius, int type, int role, int body, int segment, double nx, double ny,
                                 double curvature, double halfLength) {
    checkType(type, "particle type");
    checkParticle(radius, role, nx, ny, curvature, halfLength);
    particles.push_back(ParticleInfo{radius, nx, ny, curvature, halfLength, type, role, body, segment});
    return (int) particles.size() - 1;
}

void DEMContactForce::getParticleParameters(int index, double& radius, int& type, int& role, int& body,
                                            int& segment, double& nx, double& ny, double& curvature,
                                            double& halfLength) const {
    ASSERT_VALID_INDEX(index, particles);
    const ParticleInfo& p = particles[index];
    radius = p.radius;
    type = p.type;
    role = p.role;
    body = p.body;
    segment = p.segment;
    nx = p.nx;
    ny = p.ny;
    curvature = p.curvature;
    halfLength = p.halfLength;
}

void DEMContactForce::setParticleParameters(int index, double radius, int type, int role, int body, int segment,
                                            double nx, double ny, double curvature, double halfLength) {
    ASSERT_VALID_INDEX(index, particles);
    checkType(type, "particle type");
    checkParticle(radius, role, nx, ny, curvature, halfLength);
    particles[index] = ParticleInfo{radius, nx, ny, curvature, halfLength, type, role, body, segment};
}

void DEMContactForce::setPairParameters(int type1, int type2, double eStar, double damping, double kn, double mu,
                                        double gammaT, double muR) {
    checkType(type1, "type1");
    checkType(type2, "type2");
    PairInfo p{eStar, damping, kn, mu, gammaT, muR};
    pairs[type1 * numTypes + type2] = p;
    pairs[type2 * numTypes + type1] = p;
}

void DEMContactForce::getPairParameters(int type1, int type2, double& eStar, double& damping, double& kn,
                                        double& mu, double& gammaT, double& muR) const {
    checkType(type1, "type1");
    checkType(type2, "type2");
    const PairInfo& p = pairs[type1 * numTypes + type2];
    eStar = p.eStar;
    damping = p.damping;
    kn = p.kn;
    mu = p.mu;
    gammaT = p.gammaT;
    muR = p.muR;
}

void DEMContactForce::setNormalLaw(int law) {
    if (law < Hertz || law > Linear)
        throw OpenMMException("DEMContactForce: normal law = " + to_string(law) +
                              "; use Hertz (0), HertzKuwabaraKono (1), HertzTsuji (2) or Linear (3)");
    normalLaw = law;
}

void DEMContactForce::setTangentialLaw(int law) {
    if (law != TangentialNone && law != Coulomb)
        throw OpenMMException("DEMContactForce: tangential law = " + to_string(law) +
                              "; use TangentialNone (0) or Coulomb (1)");
    tangentialLaw = law;
}

void DEMContactForce::setRollingLaw(int law) {
    if (law != RollingNone && law != RollingConstant)
        throw OpenMMException("DEMContactForce: rolling law = " + to_string(law) +
                              "; use RollingNone (0) or RollingConstant (1)");
    rollingLaw = law;
}

void DEMContactForce::setCutoffDistance(double distance) {
    if (!(distance > 0.0))
        throw OpenMMException("DEMContactForce: cutoff = " + to_string(distance) + " mm; it must be > 0");
    cutoff = distance;
}

void DEMContactForce::setBodyRotates(int body, bool rotates) {
    if (body < 0)
        throw OpenMMException("DEMContactForce: body = " + to_string(body) + "; body ids are >= 0");
    auto it = lower_bound(rotatingBodies.begin(), rotatingBodies.end(), body);
    bool present = (it != rotatingBodies.end() && *it == body);
    if (rotates && !present)
        rotatingBodies.insert(it, body);
    else if (!rotates && present)
        rotatingBodies.erase(it);
}

bool DEMContactForce::getBodyRotates(int body) const {
    return binary_search(rotatingBodies.begin(), rotatingBodies.end(), body);
}

ForceImpl* DEMContactForce::createImpl() const {
    return new DEMContactForceImpl(*this);
}

void DEMContactForce::updateParametersInContext(Context& context) {
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).updateParametersInContext(getContextImpl(context));
}

vector<double> DEMContactForce::getEvents(Context& context) {
    vector<double> events;
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).drainEvents(getContextImpl(context), events);
    return events;
}

vector<double> DEMContactForce::getContactState(Context& context) {
    vector<double> state;
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).getContactState(getContextImpl(context), state);
    return state;
}

void DEMContactForce::setContactState(Context& context, const vector<double>& state) {
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).setContactState(getContextImpl(context), state);
}

double DEMContactForce::getMaxOverlapFraction(Context& context) {
    return dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).getMaxOverlapFraction(getContextImpl(context));
}
